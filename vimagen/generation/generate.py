"""The generator: a work plan of units, each unit an oracle run over its own seed block, written as one shard.

Which episodes a dataset holds is a pure function of its options: `--n` episodes are spread evenly over the
tasks (the first `n % len(tasks)` tasks, in the order given, get one more), each task's episodes are cut into
units of at most `unit_size` (default `UNIT_SIZE`), and unit u of a task tries seeds `seed + u * SEED_STRIDE`,
`+1`, ... until it has its count of successful episodes. A failed seed is counted with its reason and never
retried. Units are independent, so any number of workers, a Ray cluster or several machines (`shard_index` of
`num_shards`: every `num_shards`-th unit of the plan) produce the same shards, byte for byte. The plan and the
records passed between the generation modules are in job.py; `iter_unit` here runs one unit into its shard.

`run_job` drives one job into an output directory: it resumes an interrupted output made with the same options
(keeping a shard only if it has the size and SHA-256 the manifest recorded), refuses one made with other options
or holding anything vimagen did not write, records every finished unit in the manifest (manifest.py) and, once
every unit is done, writes `meta.json` and the dataset card (card.py). Nothing is rewritten that would not change.
"""
from __future__ import annotations

import contextlib
import os
import re
import time
from pathlib import Path
from typing import Callable, Iterator

from vimagen import GENERATOR_VERSION
from vimagen.generation.card import card_text
from vimagen.generation.job import (
    SEED_STRIDE,
    Backend,
    EpisodeDone,
    GenerationError,
    Job,
    UnitResult,
    WorkUnit,
    dispatch_order,
    row_config,
)
from vimagen.generation.lock import locked
from vimagen.generation.manifest import (
    CARD,
    MANIFEST,
    META,
    Failure,
    Manifest,
    UnitRecord,
    differences,
    load_manifest,
)
from vimagen.recorder import GenerationConfig, ShardWriter, file_sha256
from vimagen.sim.episode import run_episode
from vimagen.sim.world import World
from vimagen.writers import TEMP_NAME, write_json_atomic, write_text_atomic


def rss_bytes() -> int:
    """This process's resident memory now (Linux /proc; 0 where unavailable)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def iter_unit(unit: WorkUnit, out_dir: Path, config: GenerationConfig, world: World,
              worker: int = 0) -> Iterator[EpisodeDone]:
    """Generate one unit into its shard, yielding after every seed tried; returns the UnitResult.

    Closing the generator early leaves no shard (ShardWriter removes its temporary file)."""
    result = UnitResult(unit)
    t0 = time.perf_counter()
    with ShardWriter(Path(out_dir) / unit.shard_name, config.to_dict()) as shard:
        seed = unit.first_seed
        while result.episodes < unit.count:
            if seed >= unit.first_seed + SEED_STRIDE:
                raise GenerationError(f"{unit.task}: unit {unit.unit} ran out of seeds; its oracle keeps failing "
                                      f"({result.failures[-1][1] if result.failures else 'no reason'})")
            episode = run_episode(world, unit.task, unit.partition, seed, oracle_style=config.oracle_style)
            result.seeds_tried += 1
            if episode.success:
                shard.write(episode)
                result.episodes += 1
                result.actions += len(episode.actions)
            else:
                result.failures.append((seed, episode.failure or "unknown"))
            seed += 1
            yield EpisodeDone(unit.task, episode.success, worker, rss_bytes())
    result.seconds = time.perf_counter() - t0
    return result


# ----------------------------------------------------------------------------------------- the output
SHARD_NAME = re.compile(r"[a-z0-9_]+-(?:train|L[1-4])-\d{5}\.parquet")  # SHARD_PATTERN's names
def is_temporary(name: str) -> bool:
    return TEMP_NAME.fullmatch(name) is not None


def foreign_entries(out_dir: Path, manifest: Manifest | None) -> list[Path]:
    """What in `out_dir` no generation wrote: anything but manifest.json, meta.json, the card, the shards the
    manifest lists or plans (any shard-named file when there is no readable manifest) and the temporaries of
    these or of any shard-named file."""
    shards: set[str] | None = None
    if manifest is not None:
        shards = set(manifest.units)
        try:
            shards |= {u.shard_name for u in Job.from_fingerprint(manifest.job).units()}
        except (KeyError, TypeError, ValueError):
            shards = None

    def ours(name: str) -> bool:
        if name in (MANIFEST, META, CARD):
            return True
        return name in shards if shards is not None else SHARD_NAME.fullmatch(name) is not None

    out = []
    for path in sorted(out_dir.iterdir()):
        temp = TEMP_NAME.fullmatch(path.name)
        name = temp["name"] if temp else path.name
        if path.is_symlink() or not path.is_file() or not (ours(name) or temp and SHARD_NAME.fullmatch(name)):
            out.append(path)
    return out


def _refuse_foreign(out_dir: Path, foreign: list[Path]) -> None:
    if foreign:
        what = "directory" if foreign[0].is_dir() else "file"
        raise ValueError(f"output {out_dir} holds {foreign[0].name}, a {what} vimagen did not write"
                         f"{f' (and {len(foreign) - 1} more)' if len(foreign) > 1 else ''}; move it out of the "
                         f"dataset or choose another --out")


def open_output(out_dir: Path, job: Job, overwrite: bool = False) -> Manifest:
    """The manifest to continue: new for an absent or empty directory, the existing one for an output made with
    the same options (after removing what an interruption left: temporaries, shards it does not list or that no
    longer match their recorded size and SHA-256).

    Nothing that vimagen did not write is ever removed: a directory holding anything else is refused (ValueError
    naming the first such file), as is an output made with other options unless `overwrite`, which removes it."""
    fresh = Manifest(job.fingerprint(), job.command(), len(job.units()))
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir} is a file; give a directory")
    entries = sorted(out_dir.iterdir()) if out_dir.is_dir() else []
    if not entries:
        return fresh
    if not (out_dir / MANIFEST).exists():
        if foreign_entries(out_dir, None) or not all(is_temporary(p.name) for p in entries):
            raise ValueError(f"output {out_dir} already exists and is not a vimagen dataset (no {MANIFEST}; it "
                             f"holds {entries[0].name}); choose another --out")
        for path in entries:  # only what a run killed before its first manifest write left
            path.unlink()
        return fresh
    try:
        old = load_manifest(out_dir)
    except ValueError:
        if not overwrite:
            raise
        old = None
    if old is not None and old.job == job.fingerprint():
        _refuse_foreign(out_dir, foreign_entries(out_dir, old))
        old.units_planned = fresh.units_planned  # the plan is the options' (a count edited by hand is put right)
        return _tidy(out_dir, old)
    why = "; ".join(differences(old.job, job.fingerprint())) if old else "unreadable manifest"
    if not overwrite:
        raise ValueError(f"output {out_dir} already exists and was made with other options ({why}); resume it "
                         f"with its own command, choose another --out, or pass --overwrite to replace it")
    _refuse_foreign(out_dir, foreign_entries(out_dir, old))
    for path in entries:
        path.unlink()
    return fresh


def shard_intact(path: Path, rec: UnitRecord) -> bool:
    """Whether the shard on disk is the one the manifest recorded (size, then SHA-256 where recorded)."""
    try:
        if path.stat().st_size != rec.bytes:
            return False
    except FileNotFoundError:
        return False
    return not rec.sha256 or file_sha256(path) == rec.sha256


def _tidy(out_dir: Path, manifest: Manifest) -> Manifest:
    for path in out_dir.iterdir():
        if is_temporary(path.name):
            path.unlink()
    for name, rec in list(manifest.units.items()):
        if rec.contradiction() or not shard_intact(out_dir / name, rec):
            del manifest.units[name]  # lost or altered since (the shard or its record): generate it again
    for shard in out_dir.glob("*.parquet"):
        if shard.name not in manifest.units:
            shard.unlink()  # renamed into place just before a kill and never recorded, or altered since
    return manifest


def unit_record(result: UnitResult, out_dir: Path) -> UnitRecord:
    u = result.unit
    path = out_dir / u.shard_name
    return UnitRecord(u.shard_name, u.task, u.partition, u.unit, u.first_seed, result.episodes, result.actions,
                      result.seeds_tried, [Failure(s, why) for s, why in result.failures],
                      round(result.seconds, 3), path.stat().st_size, file_sha256(path))


def run_job(out_dir: Path, job: Job, backend: Backend, overwrite: bool = False,
            on_start: Callable[[Manifest], None] | None = None,
            on_event: Callable[[EpisodeDone | UnitResult], None] | None = None) -> Manifest:
    """Generate (or finish) `job` into `out_dir`; returns the manifest. Interrupting it at any moment leaves an
    output that the same call completes. Raises ValueError for unusable output, GenerationError when a unit
    fails."""
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir} is a file; give a directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    with locked(out_dir):
        manifest = open_output(out_dir, job, overwrite)
        manifest.save(out_dir)  # writes nothing when a finished output is resumed as it is
        if on_start is not None:
            on_start(manifest)
        pending = dispatch_order([u for u in job.units() if u.shard_name not in manifest.units])
        t0, before = time.perf_counter(), manifest.wall_seconds
        if pending:
            try:
                with contextlib.closing(backend.run(pending, out_dir, job.config)) as events:
                    for event in events:
                        if isinstance(event, UnitResult):
                            manifest.units[event.unit.shard_name] = unit_record(event, out_dir)
                            manifest.wall_seconds = round(before + time.perf_counter() - t0, 3)
                            manifest.save(out_dir)
                        if on_event is not None:
                            on_event(event)
            finally:
                manifest.wall_seconds = round(before + time.perf_counter() - t0, 3)
                manifest.save(out_dir)
        if manifest.complete:
            finish(out_dir, manifest)
    return manifest


def finish(out_dir: Path, manifest: Manifest) -> None:
    """Write meta.json and the dataset card of a complete output (each only if it would change)."""
    write_json_atomic(out_dir / META, summary(manifest))
    write_text_atomic(out_dir / CARD, card_text(out_dir, manifest))


def summary(manifest: Manifest) -> dict:
    """meta.json: the dataset in one page (counts per task, failures with their reasons, the shards)."""
    per_task: dict[str, dict] = {}
    for rec in sorted(manifest.units.values(), key=lambda r: (r.task, r.unit)):
        t = per_task.setdefault(rec.task, {"episodes": 0, "actions": 0, "seeds_tried": 0, "failures": []})
        t["episodes"] += rec.episodes
        t["actions"] += rec.actions
        t["seeds_tried"] += rec.seeds_tried
        t["failures"] += [{"seed": f.seed, "reason": f.reason} for f in rec.failures]
    return {
        "kind": "episodes",
        "generator_version": manifest.job.get("generator_version", GENERATOR_VERSION),
        "config": row_config(manifest.job),
        "job": manifest.job,
        "command": manifest.command,
        "episodes": manifest.episodes,
        "actions": manifest.actions,
        "seconds": manifest.wall_seconds,
        "tasks": per_task,
        "shards": sorted(manifest.units),
    }
