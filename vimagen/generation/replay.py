"""Replay check: generate a dataset's shards again from their seeds and compare the bytes.

Generation is deterministic (same task, partition, seed and generator version give the same bytes), so a shard whose
content was edited, an image cell swapped for another valid image with every hash fixed up to match, disagrees with
its replay although each of its own checks passes. `vimagen validate DS --replay K` runs this on K shards spread over
the dataset (all of them when K is at least the number of shards).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from vimagen import GENERATOR_VERSION
from vimagen.generation.generate import iter_unit
from vimagen.generation.job import Job, drive
from vimagen.recorder import file_sha256


def spread(names: list[str], k: int) -> list[str]:
    """k of `names` (sorted), evenly spaced from the first to the last; all of them when k >= len(names)."""
    names = sorted(names)
    if k >= len(names):
        return names
    if k <= 0:
        return []
    if k == 1:
        return names[:1]
    step = (len(names) - 1) / (k - 1)
    return [names[round(i * step)] for i in range(k)]


def replay_problems(path: Path, job: Job, k: int) -> list[str]:
    """One line per replayed shard of `job` whose bytes differ from a fresh generation of its unit (none: all
    agree)."""
    from vimagen.sim.world import World

    planned = {u.shard_name: u for u in job.units()}

    if job.config.generator_version != GENERATOR_VERSION:
        return [f"--replay: the dataset was made by {job.config.generator_version}, this is {GENERATOR_VERSION}; "
                f"a replay can only check a dataset of this generator version (install that one, or regenerate)"]
    present = [name for name in planned if (path / name).is_file()]
    problems = []
    world = World()
    try:
        with tempfile.TemporaryDirectory(prefix="vimagen-replay-") as tmp:
            for name in spread(present, k):
                drive(iter_unit(planned[name], Path(tmp), job.config, world))
                fresh = Path(tmp) / name
                if file_sha256(fresh) != file_sha256(path / name):
                    problems.append(f"{name}: its episodes differ from a replay of their seeds (content edited, e.g. "
                                    f"an image swapped with the hashes fixed up); delete it and run "
                                    f"`{job.command()}` again: a resume regenerates it")
                fresh.unlink()
    finally:
        world.close()
    return problems
