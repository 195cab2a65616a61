"""A whole conversion: episode shards in, conversation shards and meta.json out.

Each input shard becomes one output shard of the same name, converted by one worker (shards are independent,
so the work spreads over processes and the result does not depend on their number). A shard is written to a
temporary name and renamed, so a run that stops leaves complete shards only; running the same command again
converts the shards still missing. meta.json says "complete": false until every shard is there.
"""

from __future__ import annotations

import json
import multiprocessing
import time
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from detectors import ExactDetector, NoiseError, parse_noise
from vimagen import GENERATOR_VERSION
from vimagen.recorder import temp_name

from .auxiliary import AUX_SETS, aux_samples
from .episodes import ConvertError, open_shard, read_episodes, shard_paths
from .perception import Perception
from .samples import ANSWER_MODES, IMAGE_ORDERS, MAIN_FORMATS, main_samples
from .writer import SampleShardWriter

FORMATS = MAIN_FORMATS + tuple(AUX_SETS)
KIND = "conversations"
DEFAULT_MAX_HISTORY = 4
MIX_MAIN = "d-inbc"  # the main set that --mix adds, as in LLaRA's D-inBC + Aux runs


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
        noise: main sets only: detector noise of the descriptions, e.g. "loc=0.5,drop=0.1" (detectors.noise);
            draws seeded per (episode, image), so a noisy set is the same on every run.
        noise_on: which descriptions the noise degrades: "prompt", "observations" or both (comma list).
    """

    format: str
    answer: str = "multi"
    image_order: str | None = None
    max_history: int | None = None
    mix: bool = False
    seed: int = 0
    noise: str | None = None
    noise_on: str | None = None

    def resolved(self) -> ConvertOptions:
        """Checked options with the format's defaults filled in. Raises ConvertError."""
        if self.format not in FORMATS:
            raise ConvertError(f"unknown format {self.format!r}; choose one of {', '.join(FORMATS)}")
        if self.answer not in ANSWER_MODES:
            raise ConvertError(
                f"unknown answer mode {self.answer!r}; choose one of {', '.join(ANSWER_MODES)}"
            )
        image_order, max_history = self.image_order, self.max_history
        if self.format == "litevlp-m":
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
        if self.mix and self.format not in AUX_SETS:
            raise ConvertError("--mix applies to the auxiliary formats (aux-b, aux-d) only")
        if self.format in AUX_SETS and self.answer != "multi" and not self.mix:
            raise ConvertError("--answer applies to the main formats (and to --mix) only")
        noise, noise_on = None, None
        if self.noise or self.noise_on:
            if self.format not in MAIN_FORMATS:
                raise ConvertError("--noise and --noise-on apply to the main formats (d-inbc, inbc, litevlp-s, "
                                   "litevlp-m) only")
            try:
                spec = parse_noise(self.noise, self.noise_on)
            except NoiseError as err:
                raise ConvertError(str(err)) from None
            noise, noise_on = spec.text() or None, ",".join(spec.on) if spec.active else None
        return ConvertOptions(self.format, self.answer, image_order, max_history, self.mix, self.seed, noise,
                              noise_on)

    def perception(self) -> Perception:
        """The detector of every description: exact boxes, with the options' noise."""
        return Perception(ExactDetector(), parse_noise(self.noise, self.noise_on))

    def to_dict(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}


def _reads(options: ConvertOptions) -> dict:
    """Which optional columns the format needs."""
    if options.format == "inbc":
        return {}
    if options.format in ("d-inbc", "litevlp-s"):
        return {"asset_segm": True}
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
            for ep in episodes:
                write(
                    main_samples(
                        ep,
                        options.format,
                        options.perception(),
                        options.answer,
                        options.image_order or "collection",
                        options.max_history or 0,
                    )
                )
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


def read_meta(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except ValueError:
        raise ConvertError(f"{path} is not valid JSON; remove the directory and convert again") from None


def write_meta(path: Path, meta: dict) -> None:
    tmp = temp_name(path)
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    tmp.replace(path)


def source_info(dataset: Path, shards: list[Path]) -> dict:
    meta = read_meta(dataset / "meta.json") if dataset.is_dir() else None
    return {
        "path": str(dataset.resolve()),
        "shards": [s.name for s in shards],
        "config": (meta or {}).get("config"),
    }


def prepare_output(out: Path, options: ConvertOptions, source: dict) -> dict:
    """Check `out` (absent, empty, or a conversion with the same options and source); write its first meta."""
    meta_path = out / "meta.json"
    if out.exists() and not out.is_dir():
        raise ConvertError(f"output {out} exists and is not a directory; choose another --out")
    if out.is_dir() and any(out.iterdir()):
        meta = read_meta(meta_path)
        if meta is None or meta.get("kind") != KIND:
            raise ConvertError(
                f"output {out} already exists and is not a conversion; choose another --out or remove it"
            )
        if meta.get("options") != options.to_dict() or meta.get("source") != source:
            raise ConvertError(
                f"output {out} holds a conversion with other options or another source "
                f"({meta.get('options')}); choose another --out or remove it"
            )
        return meta
    out.mkdir(parents=True, exist_ok=True)
    meta = {
        "kind": KIND,
        "format": options.format,
        "options": options.to_dict(),
        "source": source,
        "converter_version": GENERATOR_VERSION,
        "complete": False,
    }
    write_meta(meta_path, meta)
    return meta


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


def convert_dataset(
    dataset: str | Path,
    out: str | Path,
    options: ConvertOptions,
    workers: int = 2,
    on_shard: Callable[[str, dict], None] | None = None,
) -> dict:
    """Convert every shard of `dataset` not yet in `out`; returns the final meta (also in meta.json)."""
    dataset, out = Path(dataset), Path(out)
    options = options.resolved()
    shards = shard_paths(dataset)
    for shard in shards:
        open_shard(shard)  # fail early, before any output, on a shard that is not an episode shard
    meta = prepare_output(out, options, source_info(dataset, shards))
    todo = [(s, out / s.name, options) for s in shards if not (out / s.name).exists()]
    t0 = time.perf_counter()
    if workers <= 1 or len(todo) <= 1:
        results = map(_convert_unit, todo)
        _drain(results, on_shard)
    else:
        with multiprocessing.get_context("fork").Pool(min(workers, len(todo))) as pool:
            _drain(pool.imap_unordered(_convert_unit, todo), on_shard)
    meta.update(count_samples([out / s.name for s in shards]))
    meta.update(
        {
            "complete": True,
            "shards": [s.name for s in shards],
            "seconds": round(meta.get("seconds", 0.0) + time.perf_counter() - t0, 3),
        }
    )
    write_meta(out / "meta.json", meta)
    return meta


def _drain(results, on_shard) -> None:
    for name, counts in results:
        if on_shard is not None:
            on_shard(name, counts)
