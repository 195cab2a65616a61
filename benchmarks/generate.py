"""Generator cost per task in render units, and peak memory of one generating process.

    python benchmarks/generate.py [--tasks all] [--episodes 20] [--render-unit ../shared/bench/render_unit.py]

For each task: the median wall seconds of one oracle episode (scene, physics, rendering, PNG encoding, row
building; recording to Parquet excluded as it is done in bulk), divided by the render unit (the median seconds of
one 256x128 TinyRenderer frame), which is measured in this same run by the shared script before the first task and
after every task: each task is divided by the units measured beside it, so a machine whose load changes during the
run still gives ratios that hold. Prints a table and the mean over the tasks.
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
    units = [render_unit(args.render_unit)]  # also after every task: a task's ratio uses the units beside it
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
        units.append(render_unit(args.render_unit))
        rows.append((task, statistics.median(times), ok, steps, (units[-2] + units[-1]) / 2))
    unit = statistics.median(units)
    print(f"render unit: {unit * 1000:.2f} ms (median of {len(units)}, measured before the first task and after "
          f"each; each task is divided by the mean of the two beside it)")
    print(f"{'task':28s} {'s/episode':>10s} {'render units':>13s} {'success':>9s} {'actions/ep':>10s}")
    ratios = []
    for task, sec, ok, steps, beside in rows:
        ratios.append(sec / beside)
        print(f"{task:28s} {sec:10.4f} {sec / beside:13.1f} {ok:4d}/{args.episodes:<4d} {steps / args.episodes:10.2f}")
    print(f"mean over the {len(rows)} tasks: {statistics.mean(ratios):.1f} render units per episode, median "
          f"{statistics.median(ratios):.1f}, largest {max(ratios):.1f}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # ru_maxrss is in KiB on Linux
    print(f"peak resident memory of this process: {peak_mb:.0f} MB")


if __name__ == "__main__":
    main()
