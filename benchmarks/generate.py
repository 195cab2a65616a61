"""Generator cost per task in render units, and peak memory of one generating process.

    python benchmarks/generate.py [--tasks all] [--episodes 20] [--render-unit ../shared/bench/render_unit.py]

For each task: the median wall seconds of one oracle episode (scene, physics, rendering, PNG encoding, row
building; recording to Parquet excluded as it is done in bulk), divided by the render unit (the median seconds of
one 256x128 TinyRenderer frame), which is measured in this same run by the shared script. Prints a table.
"""
from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

from vimagen.recorder import episode_row
from vimagen.sim.episode import run_episode
from vimagen.sim.partitions import PARTITION_TASKS
from vimagen.sim.tasks import TASKS
from vimagen.sim.world import World

DEFAULT_UNIT = Path(__file__).resolve().parents[1].parent / "shared" / "bench" / "render_unit.py"


def render_unit(script: Path) -> float:
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=True).stdout
    return float(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="all")
    ap.add_argument("--partition", default=None, help="default: train, or L4 for the L4-only tasks")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--render-unit", type=Path, default=DEFAULT_UNIT)
    args = ap.parse_args()
    tasks = list(TASKS) if args.tasks == "all" else args.tasks.split(",")
    units = [render_unit(args.render_unit)]
    world = World()
    rows = []
    for task in tasks:
        partition = args.partition or ("train" if task in PARTITION_TASKS["train"] else "L4")
        run_episode(world, task, partition, 10_000)  # warm the caches (shape files, textures)
        times, ok, steps = [], 0, 0
        for seed in range(args.episodes):
            t0 = time.perf_counter()
            ep = run_episode(world, task, partition, seed)
            if ep.success:
                episode_row(ep, {})
            times.append(time.perf_counter() - t0)
            ok += ep.success
            steps += len(ep.actions)
        rows.append((task, statistics.median(times), ok, steps))
    units.append(render_unit(args.render_unit))
    unit = statistics.median(units)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"render unit: {unit * 1000:.2f} ms (median of {units})")
    print(f"{'task':28s} {'s/episode':>10s} {'render units':>13s} {'success':>9s} {'actions/ep':>10s}")
    for task, sec, ok, steps in rows:
        print(f"{task:28s} {sec:10.4f} {sec / unit:13.1f} {ok:4d}/{args.episodes:<4d} {steps / args.episodes:10.2f}")
    print(f"peak resident memory of this process: {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
