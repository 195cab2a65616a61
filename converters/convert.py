"""A whole conversion: episode shards in, conversation shards and meta.json out.

Each input shard becomes one output shard of the same name, converted by one worker (shards are independent,
so the work spreads over processes and the result does not depend on their number). A shard is written to a
temporary name and renamed, so a run that stops leaves complete shards only; running the same command again
converts the shards still missing. meta.json says "complete": false until every shard is there, and records
each output shard's size and SHA-256 with the SHA-256 of the source shard it came from ("outputs"), so a resume
keeps only what is intact and current. The source must be a complete generation unless --allow-partial.
"""

from __future__ import annotations

import os
import shutil
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from detectors import ExactDetector, NoiseSpec
from vimagen import GENERATOR_VERSION
from vimagen.dataset import Source, open_source
from vimagen.generation.job import row_config
from vimagen.generation.lock import locked
from vimagen.generation.manifest import differences
from vimagen.recorder import file_sha256
from vimagen.writers import TEMP_NAME, write_json_atomic

from .auxiliary import AUX_SETS, MIX_FORMATS, aux_samples
from .episodes import ConvertError, DatasetError, check_actions, open_shard, read_episodes, shard_paths
from .formats import ANSWER_MODES, D_INBC, IMAGE_ORDERS, INBC, LITEVLP_M, LITEVLP_S, MAIN_FORMATS, SINGLE_IMAGE_FORMATS
from .meta import KIND, ConversionMeta, read_json  # noqa: F401  (KIND re-exported)
from .perception import Perception
from .pool import pool_context, worker_init
from .retries import RETRY_FORMATS, check_retry_counts, retry_samples
from .samples import Describer, main_samples
from .writer import SampleShardWriter

FORMATS = MAIN_FORMATS + tuple(AUX_SETS)
DEFAULT_MAX_HISTORY = 4
MIX_MAIN = D_INBC  # the main set that --mix adds, as in LLaRA's D-inBC + Aux runs
EXPORT_DIRS = ("llara", "internvl")  # what `convert --export` writes into the conversion


@dataclass(frozen=True)
class ConvertOptions:
    """Options that decide the samples of a conversion (worker counts do not).

    Args:
        format: one of FORMATS.
        answer: main sets: "multi" (every remaining action, LLaRA's default) or "single" (the next one).
        image_order: litevlp-m only: "collection" (image tokens at the start) or "interleaved".
        max_history: litevlp-m only: at most this many earlier observations as images.
        mix: aux sets only: add the D-inBC samples and keep, per input shard, at most as many samples of each
            auxiliary set as there are D-inBC samples (LLaRA's 1:1 mix).
        seed: seeds the auxiliary questions' template draws and the mix's choice.
        noise: main sets only: detector noise of the descriptions and which descriptions it degrades (`on`),
            parsed from the command line's "loc=0.5,drop=0.1" (detectors.parse_noise); draws seeded per
            (episode, image), so a noisy set is the same on every run. Text only in meta.json (`to_dict`).
        retries: main sets only: add retry samples, the requests after missed picks (converters.retries), in the
            set "<format>-retry". None when off, so conversions made before it resume.
        retry_misses: with retries: per suction action, one retry sample with each count of misses 1 .. this.
            None for 1, so conversions made before it resume.
        retry_counts: with retry_misses: "each" (a sample per count, None so conversions made before it resume) or
            "one" (one sample per action, its count drawn from 1 .. retry_misses).
    """

    format: str
    answer: str = "multi"
    image_order: str | None = None
    max_history: int | None = None
    mix: bool = False
    seed: int = 0
    noise: NoiseSpec | None = None
    retries: bool | None = None
    retry_misses: int | None = None
    retry_counts: str | None = None

    def resolved(self) -> ConvertOptions:
        """Checked options with the format's defaults filled in. Raises ConvertError."""
        if self.format not in FORMATS:
            raise ConvertError(f"unknown format {self.format!r}; choose one of {', '.join(FORMATS)}")
        if self.answer not in ANSWER_MODES:
            raise ConvertError(
                f"unknown answer mode {self.answer!r}; choose one of {', '.join(ANSWER_MODES)}"
            )
        image_order, max_history = self.image_order, self.max_history
        if self.format == LITEVLP_M:
            image_order = image_order or "collection"
            if image_order not in IMAGE_ORDERS:
                raise ConvertError(
                    f"unknown image order {image_order!r}; choose one of {', '.join(IMAGE_ORDERS)}"
                )
            max_history = DEFAULT_MAX_HISTORY if max_history is None else max_history
            if max_history < 0:
                raise ConvertError(f"--max-history must be >= 0 (got {max_history})")
        elif image_order is not None or max_history is not None:
            raise ConvertError("--image-order and --max-history apply to --format litevlp-m only")
        if self.mix and self.format not in MIX_FORMATS:
            raise ConvertError(f"--mix is LLaRA's D-inBC mix and applies to its auxiliary formats "
                               f"({', '.join(MIX_FORMATS)}) only")
        if self.format in AUX_SETS and self.answer != "multi" and not self.mix:
            raise ConvertError("--answer applies to the main formats (and to --mix) only")
        noise = self.noise
        if noise is not None:
            if self.format not in MAIN_FORMATS:
                raise ConvertError("--noise and --noise-on apply to the main formats (d-inbc, inbc, litevlp-s, "
                                   "litevlp-m) only")
            # No level: no noise. Levels that are all 0 keep their text, and `on` only matters when active.
            noise = None if not noise.levels else noise if noise.active else NoiseSpec(noise.levels)
        if self.retries and self.format not in RETRY_FORMATS:
            raise ConvertError(f"--retry-samples applies to the main formats ({', '.join(RETRY_FORMATS)}) only")
        if self.retry_misses is not None and not (self.retries and self.retry_misses >= 1):
            raise ConvertError(f"--retry-misses must be >= 1 and goes with --retry-samples (got {self.retry_misses})")
        misses = self.retry_misses if self.retries and self.retry_misses != 1 else None
        counts = None if self.retry_counts in (None, "each") else self.retry_counts  # each: as before the option
        if counts is not None:
            check_retry_counts(counts)
            if misses is None:
                raise ConvertError("--retry-counts goes with --retry-samples and --retry-misses above 1")
        return ConvertOptions(self.format, self.answer, image_order, max_history, self.mix, self.seed, noise,
                              True if self.retries else None, misses, counts)

    def perception(self) -> Perception:
        """The detector of every description: exact boxes, with the options' noise."""
        return Perception(ExactDetector(), self.noise or NoiseSpec())

    def to_dict(self) -> dict:
        """The options as meta.json holds them: the noise as its option text (`noise`, and `noise_on` when active)."""
        d = {k: v for k, v in asdict(self).items() if v is not None and k != "noise"}
        if self.noise is not None:
            d["noise"] = self.noise.text()
            if self.noise.active:
                d["noise_on"] = ",".join(self.noise.on)
        return d


def _reads(options: ConvertOptions) -> dict:
    """Which optional columns the format needs."""
    if options.format in SINGLE_IMAGE_FORMATS:  # retry samples read the frames' segmentation
        return {"asset_segm": options.format != INBC, "frame_segm": bool(options.retries)}
    return {"asset_segm": True, "asset_rgb": True, "frame_segm": True}


def convert_shard(shard: Path, out: Path, options: ConvertOptions) -> dict[str, int]:
    """Convert one episode shard into one conversation shard; returns the sample count of each set."""
    detector = ExactDetector()
    counts: Counter = Counter()
    episodes = read_episodes(shard, **_reads(options))
    with SampleShardWriter(out) as writer:

        def write(samples) -> None:
            for s in samples:
                writer.write(s)
                counts[s.set] += 1

        if options.format in MAIN_FORMATS:
            perception = options.perception()
            for ep in episodes:
                describer = Describer(ep, perception)  # the episode's detections, located once for both sets
                write(
                    main_samples(
                        ep,
                        options.format,
                        perception,
                        options.answer,
                        options.image_order or "collection",
                        options.max_history or 0,
                        describer=describer,
                    )
                )
                if options.retries:
                    write(retry_samples(ep, options.format, describer, options.answer,
                                        options.image_order or "collection", options.max_history or 0,
                                        options.retry_misses or 1, options.retry_counts or "each"))
        elif not options.mix:
            for ep in episodes:
                for samples in aux_samples(ep, AUX_SETS[options.format], detector, options.seed).values():
                    write(samples)
        else:
            pools: dict[str, list] = {name: [] for name in AUX_SETS[options.format]}
            n_main = 0
            for ep in episodes:
                main = list(main_samples(ep, MIX_MAIN, detector, options.answer))
                n_main += len(main)
                write(main)
                for name, samples in aux_samples(
                    ep, AUX_SETS[options.format], detector, options.seed
                ).items():
                    pools[name].extend(samples)
            for name, pool in pools.items():
                rng = np.random.default_rng(
                    [options.seed, zlib.crc32(name.encode()), zlib.crc32(shard.name.encode())]
                )
                keep = (
                    np.sort(rng.permutation(len(pool))[:n_main]) if len(pool) > n_main else range(len(pool))
                )
                write(pool[int(i)] for i in keep)
    return dict(counts)


def _convert_unit(args) -> tuple[str, dict[str, int]]:
    shard, out, options = args
    return shard.name, convert_shard(shard, out, options)


def write_meta(path: Path, meta: dict) -> None:
    """meta.json, atomically, and only if it changes (a finished conversion is left untouched)."""
    write_json_atomic(path, meta)


def source_info(source: Source) -> dict:
    """What identifies the source in meta.json: its path and generation options (its content is in "inputs")."""
    if source.manifest is not None:
        config = row_config(source.manifest.job)
    else:  # a shard file, or a directory without a manifest (--allow-partial): its meta.json may say
        try:
            meta = read_json(source.path / "meta.json") if source.path.is_dir() else None
        except ConvertError:
            meta = None
        config = (meta or {}).get("config")
    return {"path": str(source.path.resolve()), "config": config}


def is_ours(name: str) -> bool:
    """Names a conversion writes into its directory (shards, meta, card, exports) or their temporaries."""
    temp = TEMP_NAME.fullmatch(name)
    base = temp["name"] if temp else name
    return base.endswith(".parquet") or base in ("meta.json", "README.md", *EXPORT_DIRS)


def remove_temporaries(out: Path) -> list[str]:
    """Remove what a killed run left in conversion `out` (temporary shards, meta, export directories); only
    called while holding the output's lock, so no live run owns them. Returns their names."""
    removed = []
    for path in sorted(out.iterdir()):
        if TEMP_NAME.fullmatch(path.name) and is_ours(path.name):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path.name)
    return removed


def prepare_output(out: Path, options: ConvertOptions, source: dict) -> dict:
    """Check `out` (absent, empty, or a conversion with the same options of the same source dataset) and return
    its meta; refusals say what differs. Call with the output's lock held."""
    entries = list(out.iterdir())
    if entries and all(TEMP_NAME.fullmatch(p.name) and is_ours(p.name) for p in entries):
        remove_temporaries(out)  # a run killed before its first meta.json
        entries = []
    if entries:
        meta = ConversionMeta.read(out)
        if meta is None:
            raise ConvertError(
                f"output {out} already exists and is not a conversion; choose another --out or remove it"
            )
        why = differences(meta.options, options.to_dict())
        if why:
            raise ConvertError(
                f"output {out} holds a conversion with other options ({'; '.join(why)}); choose another --out "
                f"or remove it"
            )
        old = meta.source
        if old.get("path") != source["path"]:
            raise ConvertError(
                f"output {out} holds a conversion of another dataset ({old.get('path')}, not {source['path']}); "
                f"choose another --out or remove it"
            )
        why = differences(old.get("config") or {}, source["config"] or {})
        if why:
            raise ConvertError(
                f"output {out} holds a conversion of {source['path']} as it was generated with other options "
                f"({'; '.join(why)}); choose another --out or remove it"
            )
        remove_temporaries(out)
        return meta.data
    return {
        "kind": KIND,
        "format": options.format,
        "options": options.to_dict(),
        "source": source,
        "converter_version": GENERATOR_VERSION,
        "complete": False,
    }


def count_samples(shards: list[Path]) -> dict:
    sets, tasks, episodes, total = Counter(), Counter(), set(), 0
    for shard in shards:
        table = pq.ParquetFile(shard).read(columns=["set", "task", "episode"])
        total += table.num_rows
        sets.update(table.column("set").to_pylist())
        tasks.update(table.column("task").to_pylist())
        episodes.update(table.column("episode").to_pylist())
    return {
        "samples": total,
        "episodes": len(episodes),
        "sets": dict(sorted(sets.items())),
        "tasks": dict(sorted(tasks.items())),
    }


def output_intact(path: Path, record: dict | None, source_sha256: str) -> bool:
    """Whether output shard `path` is the one recorded, converted from the source shard as it is now."""
    if not record or record.get("source_sha256") != source_sha256:
        return False
    try:
        if path.stat().st_size != record.get("bytes"):
            return False
    except FileNotFoundError:
        return False
    return file_sha256(path) == record.get("sha256")


def convert_dataset(
    dataset: str | Path,
    out: str | Path,
    options: ConvertOptions,
    workers: int = 2,
    on_shard: Callable[[str, dict], None] | None = None,
    allow_partial: bool = False,
) -> dict:
    """Convert every shard of `dataset` not yet in `out`; returns the final meta (also in meta.json).

    The source must be a complete, intact generation unless `allow_partial` (recorded in meta.json). Resuming
    keeps an output shard only if its size and SHA-256 are those recorded and its source shard is unchanged;
    others are converted again, and what a killed run left (temporaries) is removed."""
    dataset, out = Path(dataset), Path(out)
    options = options.resolved()
    if workers < 1:
        raise ConvertError(f"--workers must be at least 1 (got {workers})")
    if workers > 1:
        pool_context(start=True)
    try:
        source = open_source(dataset, allow_partial)
    except FileNotFoundError as err:
        raise DatasetError(str(err)) from None
    except ValueError as err:
        try:
            shards = shard_paths(dataset)
        except ValueError as odd:  # something named like a shard that is no file (a FIFO would block a reader)
            raise DatasetError(str(odd)) from None
        for shard in shards:
            open_shard(shard)  # a file that is no episode shard is the clearer problem
        raise DatasetError(str(err)) from None
    for shard in source.shards:
        open_shard(shard)  # fail early, before any output, on a shard that is not an episode shard
        check_actions(shard, source.manifest.command if source.manifest else None)  # ... or on an unusable action
    if out.exists() and not out.is_dir():
        raise ConvertError(f"output {out} exists and is not a directory; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    with locked(out):
        meta = prepare_output(out, options, source_info(source))
        return _convert_into(out, source, options, meta, workers, on_shard)


def _convert_into(out: Path, source: Source, options: ConvertOptions, meta: dict, workers: int, on_shard) -> dict:
    names = [s.name for s in source.shards]
    outputs: dict[str, dict] = {n: r for n, r in (meta.get("outputs") or {}).items() if n in names}
    todo = []
    for shard in source.shards:
        dest = out / shard.name
        if output_intact(dest, outputs.get(shard.name), source.sha256[shard.name]):
            continue
        outputs.pop(shard.name, None)
        if dest.exists():
            dest.unlink()  # altered, or renamed into place just before a kill and never recorded
        todo.append((shard, dest, options))
    stale = [n for n in meta.get("shards") or [] if n not in names and (out / n).is_file()]
    for name in stale:  # converted from a source shard that is gone (the source was regenerated)
        (out / name).unlink()
    state = {
        "complete": not todo,
        "allow_partial": source.path.is_dir() and not source.complete,  # the source lacked shards
        "missing": list(source.missing),
        "inputs": dict(source.sha256),
        "outputs": outputs,
        "shards": names,
    }
    state["source"] = {**meta["source"], "complete": source.complete}
    changed = bool(todo or stale) or any(meta.get(k) != v for k, v in state.items())
    meta.update(state)
    if not changed:
        return meta  # already complete with these very inputs: nothing is written
    if todo:
        meta["complete"] = False
    write_meta(out / "meta.json", meta)
    t0 = time.perf_counter()

    def done(results) -> None:
        for name, counts in results:
            path = out / name
            outputs[name] = {
                "bytes": path.stat().st_size,
                "sha256": file_sha256(path),
                "source_sha256": source.sha256[name],
                "samples": sum(counts.values()),
            }
            write_meta(out / "meta.json", {**meta, "outputs": dict(sorted(outputs.items()))})
            if on_shard is not None:
                on_shard(name, counts)

    if workers <= 1 or len(todo) <= 1:
        done(map(_convert_unit, todo))
    else:
        with pool_context().Pool(min(workers, len(todo)), worker_init, (os.getpid(),)) as pool:
            done(pool.imap_unordered(_convert_unit, todo))
    meta.update(count_samples([out / n for n in names]))
    meta.update(
        {
            "complete": True,
            "outputs": dict(sorted(outputs.items())),
            "seconds": round(meta.get("seconds", 0.0) + time.perf_counter() - t0, 3),
        }
    )
    write_meta(out / "meta.json", meta)
    return meta
