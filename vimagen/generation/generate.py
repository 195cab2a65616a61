"""The generator: a work plan of units, each unit an oracle run over its own seed block, written as one shard.

Which episodes a dataset holds is a pure function of its options: `--n` episodes are spread evenly over the
tasks (the first `n % len(tasks)` tasks, in the order given, get one more), each task's episodes are cut into
units of at most `unit_size` (default `UNIT_SIZE`), and unit u of a task tries seeds `seed + u * SEED_STRIDE`,
`+1`, ... until it has its count of successful episodes. A failed seed is counted with its reason and never
retried. Units are independent, so any number of workers, a Ray cluster or several machines (`shard_index` of
`num_shards`: every `num_shards`-th unit of the plan) produce the same shards, byte for byte.

`run_job` drives one job into an output directory: it resumes an interrupted output made with the same options
(keeping a shard only if it has the size and SHA-256 the manifest recorded), refuses one made with other options
or holding anything vimagen did not write, records every finished unit in the manifest (manifest.py) and, once
every unit is done, writes `meta.json` and the dataset card (card.py). Nothing is rewritten that would not change.
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import os
import re
import shlex
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Protocol

from vimagen import GENERATOR_VERSION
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
from vimagen.recorder import (
    SHARD_PATTERN,
    GenerationConfig,
    ShardWriter,
    file_sha256,
    write_json_atomic,
    write_text_atomic,
)
from vimagen.sim.episode import run_episode
from vimagen.sim.tasks.base import DEFAULT_ORACLE_STYLE
from vimagen.sim.world import World

UNIT_SIZE = 50
SEED_STRIDE = 10_000  # seeds reserved per unit: far more than UNIT_SIZE plus any plausible failures
MAX_UNIT_SIZE = 1_000  # leaves SEED_STRIDE - MAX_UNIT_SIZE seeds for oracle failures
TEMP_GLOB = ".*.tmp-*"  # what ShardWriter and write_json_atomic leave behind when killed (see TEMP_NAME)


class GenerationError(RuntimeError):
    """The run cannot go on (a worker died, the oracle ran out of seeds, the output is not ours): one line."""


@dataclass(frozen=True)
class WorkUnit:
    task: str
    partition: str
    unit: int
    count: int  # successful episodes to record
    first_seed: int

    @property
    def shard_name(self) -> str:
        return SHARD_PATTERN.format(task=self.task, partition=self.partition, unit=self.unit)


@dataclass
class UnitResult:
    unit: WorkUnit
    episodes: int = 0
    actions: int = 0
    seeds_tried: int = 0
    failures: list[tuple[int, str]] = field(default_factory=list)
    seconds: float = 0.0


@dataclass(frozen=True)
class EpisodeDone:
    """One seed tried by a worker: what the progress display counts. `rss` is the worker's resident bytes."""

    task: str
    success: bool
    worker: int
    rss: int


def episodes_per_task(n: int, tasks: tuple[str, ...]) -> dict[str, int]:
    base, extra = divmod(n, len(tasks))
    return {t: base + (1 if i < extra else 0) for i, t in enumerate(tasks)}


def plan(config: GenerationConfig, unit_size: int = UNIT_SIZE) -> list[WorkUnit]:
    units = []
    for task, count in episodes_per_task(config.n, config.tasks).items():
        for u, start in enumerate(range(0, count, unit_size)):
            units.append(WorkUnit(task, config.partition, u, min(unit_size, count - start),
                                  config.seed + u * SEED_STRIDE))
    return units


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


def drive(gen, emit: Callable[[EpisodeDone], None] | None = None):
    """Run a generator such as iter_unit to its end, passing what it yields to `emit`; its return value."""
    while True:
        try:
            event = next(gen)
        except StopIteration as stop:
            return stop.value
        if emit is not None:
            emit(event)


# ------------------------------------------------------------------------------------------------ the job
@dataclass(frozen=True)
class Job:
    """Everything that decides which shards an output holds. Workers and backends do not: they change no byte."""

    config: GenerationConfig
    unit_size: int = UNIT_SIZE
    shard_index: int = 0
    num_shards: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.unit_size <= MAX_UNIT_SIZE:
            raise ValueError(f"--unit-size must be between 1 and {MAX_UNIT_SIZE} (got {self.unit_size})")
        if self.num_shards < 1:
            raise ValueError(f"--num-shards must be at least 1 (got {self.num_shards})")
        if not 0 <= self.shard_index < self.num_shards:
            raise ValueError(f"--shard-index must be in 0..{self.num_shards - 1} (got {self.shard_index})")

    def all_units(self) -> list[WorkUnit]:
        return plan(self.config, self.unit_size)

    def units(self) -> list[WorkUnit]:
        """This shard's units: every num_shards-th unit of the plan, starting at shard_index."""
        return self.all_units()[self.shard_index::self.num_shards]

    def dataset_fingerprint(self) -> dict:
        """The options that decide the whole dataset (what `merge` requires its inputs to share)."""
        return {**self.config.to_dict(), "unit_size": self.unit_size, "seed_stride": SEED_STRIDE}

    def fingerprint(self) -> dict:
        return {**self.dataset_fingerprint(), "shard_index": self.shard_index, "num_shards": self.num_shards}

    @classmethod
    def from_fingerprint(cls, d: dict) -> "Job":
        config = GenerationConfig(tuple(d["tasks"]), d["partition"], d["n"], d["seed"], d["generator_version"],
                                  d["image_format"], d.get("oracle_style", "vimagen"))  # before 0.3: our routes
        return cls(config, d["unit_size"], d["shard_index"], d["num_shards"])

    def whole(self) -> "Job":
        """The same job unsplit: what the merge of all its shards equals."""
        return Job(self.config, self.unit_size)

    def command(self) -> str:
        """The command that makes (or resumes) this output; --workers and --backend change nothing in it."""
        c = self.config
        args = ["vimagen", "generate", "--tasks", ",".join(c.tasks), "--n", str(c.n), "--seed", str(c.seed),
                "--partition", c.partition]
        if c.oracle_style != DEFAULT_ORACLE_STYLE:
            args += ["--oracle-style", c.oracle_style]
        if self.unit_size != UNIT_SIZE:
            args += ["--unit-size", str(self.unit_size)]
        if self.num_shards > 1:
            args += ["--shard-index", str(self.shard_index), "--num-shards", str(self.num_shards)]
        return " ".join(shlex.quote(a) for a in args)


def row_config(job: dict) -> dict:
    """The GenerationConfig part of a job fingerprint: what every row's `config` column holds."""
    return {f.name: job[f.name] for f in dataclasses.fields(GenerationConfig) if f.name in job}  # older: fewer


def dispatch_order(units: list[WorkUnit]) -> list[WorkUnit]:
    """Round-robin over the tasks (every task's unit 0, then unit 1, ...), so each task advances together."""
    order = {t: i for i, t in enumerate(dict.fromkeys(u.task for u in units))}
    return sorted(units, key=lambda u: (u.unit, order[u.task]))


class Backend(Protocol):
    """Runs units and yields EpisodeDone events and, once its shard is in place in out_dir, each UnitResult."""

    def run(self, units: list[WorkUnit], out_dir: Path, config: GenerationConfig) -> Iterator: ...


# ----------------------------------------------------------------------------------------- the output
@contextlib.contextmanager
def locked(out_dir: Path):
    """Hold an exclusive lock on the output directory (released by the kernel even on kill -9)."""
    fd = os.open(out_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(f"another vimagen run is writing to {out_dir}; wait for it to end") from None
        yield
    finally:
        os.close(fd)


def is_busy(path: Path) -> bool:
    """Whether a vimagen run holds the lock of directory `path` now (it is being written)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)  # closing releases the shared lock, if taken


SHARD_NAME = re.compile(r"[a-z0-9_]+-(?:train|L[1-4])-\d{5}\.parquet")  # SHARD_PATTERN's names
TEMP_NAME = re.compile(r"\.(?P<name>.+)\.tmp-\d+")  # recorder.temp_name's names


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
    from vimagen.generation.card import card_text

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
