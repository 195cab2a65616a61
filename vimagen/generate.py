"""The generator: a work plan of units, each unit an oracle run over its own seed block, written as one shard.

Which episodes a dataset holds is a pure function of its options: `--n` episodes are spread evenly over the tasks
(the first `n % len(tasks)` tasks, in the order given, get one more), each task's episodes are cut into units of at
most `UNIT_SIZE`, and unit u of a task tries seeds `seed + u * SEED_STRIDE`, `+1`, ... until it has its count of
successful episodes. A failed seed is counted with its reason and never retried.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .episode import run_episode
from .recorder import SHARD_PATTERN, GenerationConfig, ShardWriter
from .world import World

UNIT_SIZE = 50
SEED_STRIDE = 10_000  # seeds reserved per unit: far more than UNIT_SIZE plus any plausible failures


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


def run_unit(unit: WorkUnit, out_dir: Path, config: GenerationConfig, world: World | None = None,
             on_episode: Callable[[bool], None] | None = None) -> UnitResult:
    """Generate one unit into its shard. `on_episode(success)` is called after every seed tried."""
    own_world = world is None
    world = world or World()
    result = UnitResult(unit)
    t0 = time.perf_counter()
    try:
        with ShardWriter(out_dir / unit.shard_name, config.to_dict()) as shard:
            seed = unit.first_seed
            while result.episodes < unit.count:
                if seed >= unit.first_seed + SEED_STRIDE:
                    raise RuntimeError(f"{unit.task}: unit {unit.unit} ran out of seeds; oracle keeps failing")
                episode = run_episode(world, unit.task, unit.partition, seed)
                result.seeds_tried += 1
                if episode.success:
                    shard.write(episode)
                    result.episodes += 1
                    result.actions += len(episode.actions)
                else:
                    result.failures.append((seed, episode.failure or "unknown"))
                if on_episode is not None:
                    on_episode(episode.success)
                seed += 1
    finally:
        if own_world:
            world.close()
    result.seconds = time.perf_counter() - t0
    return result
