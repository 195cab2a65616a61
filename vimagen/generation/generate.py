"""The generator: a work plan of units, each unit an oracle run over its own seed block, written as one shard.

Which episodes a dataset holds is a pure function of its options: `--n` episodes are spread evenly over the
tasks (the first `n % len(tasks)` tasks, in the order given, get one more), each task's episodes are cut into
units of at most `unit_size` (default `UNIT_SIZE`), and unit u of a task tries seeds `seed + u * SEED_STRIDE`,
`+1`, ... until it has its count of successful episodes. A failed seed is counted with its reason and never
retried. Units are independent, so any number of workers, a Ray cluster or several machines (`shard_index` of
`num_shards`: every `num_shards`-th unit of the plan) produce the same shards, byte for byte.

`run_job` drives one job into an output directory: it resumes an interrupted output made with the same options,
refuses one made with other options, records every finished unit in the manifest (manifest.py) and, once every
unit is done, writes `meta.json` and the dataset card (card.py).
"""
from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import os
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
from vimagen.recorder import SHARD_PATTERN, GenerationConfig, ShardWriter, write_json_atomic
from vimagen.sim.episode import run_episode
from vimagen.sim.world import World

UNIT_SIZE = 50
SEED_STRIDE = 10_000  # seeds reserved per unit: far more than UNIT_SIZE plus any plausible failures
MAX_UNIT_SIZE = 1_000  # leaves SEED_STRIDE - MAX_UNIT_SIZE seeds for oracle failures
TEMP_GLOB = ".*.tmp-*"  # what ShardWriter and write_json_atomic leave behind when killed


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
            episode = run_episode(world, unit.task, unit.partition, seed)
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
                                  d["image_format"])
        return cls(config, d["unit_size"], d["shard_index"], d["num_shards"])

    def whole(self) -> "Job":
        """The same job unsplit: what the merge of all its shards equals."""
        return Job(self.config, self.unit_size)

    def command(self) -> str:
        """The command that makes (or resumes) this output; --workers and --backend change nothing in it."""
        c = self.config
        args = ["vimagen", "generate", "--tasks", ",".join(c.tasks), "--n", str(c.n), "--seed", str(c.seed),
                "--partition", c.partition]
        if self.unit_size != UNIT_SIZE:
            args += ["--unit-size", str(self.unit_size)]
        if self.num_shards > 1:
            args += ["--shard-index", str(self.shard_index), "--num-shards", str(self.num_shards)]
        return " ".join(shlex.quote(a) for a in args)


def row_config(job: dict) -> dict:
    """The GenerationConfig part of a job fingerprint: what every row's `config` column holds."""
    return {f.name: job[f.name] for f in dataclasses.fields(GenerationConfig)}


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


def generated_files(out_dir: Path) -> list[Path]:
    """The files a generation writes into its output (shards, temporaries, manifest, meta, card)."""
    names = {MANIFEST, META, CARD}
    return sorted(p for p in out_dir.iterdir() if p.is_file() and (
        p.name in names or p.suffix == ".parquet" or p.match(TEMP_GLOB)))


def open_output(out_dir: Path, job: Job, overwrite: bool = False) -> Manifest:
    """The manifest to continue: new for an absent or empty directory, the existing one for an output made with
    the same options (after removing what an interruption left: temporaries, shards it does not list).

    Raises ValueError (one line) for an output made with other options, unless `overwrite`, which removes it."""
    fresh = Manifest(job.fingerprint(), job.command(), len(job.units()))
    if out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"--out {out_dir} is a file; give a directory")
    entries = list(out_dir.iterdir()) if out_dir.is_dir() else []
    if not entries:
        return fresh
    ours = generated_files(out_dir)
    if not ours:
        raise ValueError(f"output {out_dir} already exists and is not a vimagen dataset; choose another --out")
    if (out_dir / MANIFEST).exists():
        try:
            old = load_manifest(out_dir)
        except ValueError:
            if not overwrite:
                raise
            old = None
        if old is not None and old.job == job.fingerprint():
            return _tidy(out_dir, old)
        why = "; ".join(differences(old.job, job.fingerprint())) if old else "unreadable manifest"
    else:
        why = "no manifest: made by an older vimagen"
    if not overwrite:
        raise ValueError(f"output {out_dir} already exists and was made with other options ({why}); resume it "
                         f"with its own command, choose another --out, or pass --overwrite to replace it")
    for path in ours:
        path.unlink()
    return fresh


def _tidy(out_dir: Path, manifest: Manifest) -> Manifest:
    for path in out_dir.glob(TEMP_GLOB):
        path.unlink()
    for name, rec in list(manifest.units.items()):
        shard = out_dir / name
        if not shard.exists() or shard.stat().st_size != rec.bytes:
            del manifest.units[name]  # lost or altered since: generate it again
    for shard in out_dir.glob("*.parquet"):
        if shard.name not in manifest.units:
            shard.unlink()  # renamed into place just before a kill, never recorded
    return manifest


def unit_record(result: UnitResult, out_dir: Path) -> UnitRecord:
    u = result.unit
    return UnitRecord(u.shard_name, u.task, u.partition, u.unit, u.first_seed, result.episodes, result.actions,
                      result.seeds_tried, [Failure(s, why) for s, why in result.failures],
                      round(result.seconds, 3), (out_dir / u.shard_name).stat().st_size)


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
        manifest.save(out_dir)
        if on_start is not None:
            on_start(manifest)
        pending = dispatch_order([u for u in job.units() if u.shard_name not in manifest.units])
        t0, before = time.perf_counter(), manifest.wall_seconds
        try:
            if pending:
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
    """Write meta.json and the dataset card of a complete output."""
    from vimagen.generation.card import write_card

    write_json_atomic(out_dir / META, summary(manifest))
    write_card(out_dir, manifest)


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
        "generator_version": GENERATOR_VERSION,
        "config": row_config(manifest.job),
        "job": manifest.job,
        "command": manifest.command,
        "episodes": manifest.episodes,
        "actions": manifest.actions,
        "seconds": manifest.wall_seconds,
        "tasks": per_task,
        "shards": sorted(manifest.units),
    }
