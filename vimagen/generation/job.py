"""The plan of a generation job and the records that cross its modules: units, their results, progress events.

This module sits below everything else in `vimagen.generation`: the manifest, the card and the stats read a job
from it, the generator and the backends run its units, and it imports none of them. `Job` is everything that
decides which shards an output holds: `--n` episodes are spread evenly over the tasks (the first `n % len(tasks)`
get one more), each task's episodes are cut into units of at most `unit_size`, and unit u of a task tries seeds
`seed + u * SEED_STRIDE`, `+1`, ... (see generate.py).
"""
from __future__ import annotations

import dataclasses
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator, Protocol

from vimagen.recorder import SHARD_PATTERN, GenerationConfig
from vimagen.sim.tasks.base import DEFAULT_ORACLE_STYLE

UNIT_SIZE = 50
SEED_STRIDE = 10_000  # seeds reserved per unit: far more than UNIT_SIZE plus any plausible failures
MAX_UNIT_SIZE = 1_000  # leaves SEED_STRIDE - MAX_UNIT_SIZE seeds for oracle failures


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


def drive(gen, emit: Callable[[EpisodeDone], None] | None = None):
    """Run a generator such as iter_unit to its end, passing what it yields to `emit`; its return value."""
    while True:
        try:
            event = next(gen)
        except StopIteration as stop:
            return stop.value
        if emit is not None:
            emit(event)
