"""Closed-loop evaluation cost in render units per evaluated step, policy time excluded.

    python benchmarks/eval.py [--policy oracle] [--partitions L1,L4] [--episodes 4] [--format d-inbc]
                              [--render-unit ../shared/bench/render_unit.py]

For each task: every episode's wall seconds (scene, requests built by the converters, parsing, physics, rendering,
the evaluation record's row with its PNGs; the Parquet write is left out as it is done in bulk), less the seconds
spent inside the policy (for the oracle policies that includes the oracle's planning the loop does for them), divided by the episode's steps; the median over the task's episodes, divided by the render
unit (the median seconds of one 256x128 TinyRenderer frame), which is measured in this same run by the shared
script before the first task and after each (a task is divided by the units beside it). Prints a table and the
median over all evaluated episodes (target: <= 4 render units per step).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from generate import DEFAULT_UNIT, render_unit

from converters.formats import D_INBC
from detectors import parse_noise
from vimagen.evaluation.loop import EvalOptions, evaluate_episode
from vimagen.evaluation.policies import load_policy
from vimagen.evaluation.records import eval_row
from vimagen.sim.partitions import PARTITION_TASKS
from vimagen.sim.tasks import TASKS
from vimagen.sim.world import World


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default="oracle")
    ap.add_argument("--partitions", default="L1,L4")
    ap.add_argument("--episodes", type=int, default=4)
    ap.add_argument("--format", default=D_INBC)
    ap.add_argument("--noise", default="")
    ap.add_argument("--record", default="policy", choices=("policy", "full"),
                    help="what each episode's record holds (vimagen eval --record)")
    ap.add_argument("--render-unit", type=Path, default=DEFAULT_UNIT)
    args = ap.parse_args()
    policy = load_policy(args.policy)
    options = EvalOptions(args.format, noise=parse_noise(args.noise), record=args.record)
    units = [render_unit(args.render_unit)]
    world = World()
    rows, per_step = [], []
    for partition in args.partitions.split(","):
        for task in (t for t in PARTITION_TASKS[partition] if t in TASKS):
            evaluate_episode(world, task, partition, 100_000, policy, options)  # warm the caches
            costs, ok, steps, policy_s = [], 0, 0, 0.0
            for k in range(args.episodes):
                t0 = time.perf_counter()
                result = evaluate_episode(world, task, partition, 200_000 + k, policy, options)
                eval_row(result, {"policy": args.policy})
                wall = time.perf_counter() - t0
                n = max(len(result.steps), 1)
                costs.append((wall - result.policy_seconds) / n)
                ok += result.success
                steps += len(result.steps)
                policy_s += result.policy_seconds
            units.append(render_unit(args.render_unit))  # a task's ratio uses the units measured beside it
            beside = (units[-2] + units[-1]) / 2
            per_step += [c / beside for c in costs]
            rows.append((task, partition, statistics.median(costs), ok, steps, policy_s, beside))
    unit = statistics.median(units)
    print(f"render unit: {unit * 1000:.2f} ms (median of {len(units)}, before the first task and after each)")
    print(f"{'task':28s} {'part':4s} {'s/step':>8s} {'RU/step':>8s} {'success':>8s} {'steps':>6s} {'policy s':>9s}")
    for task, partition, sec, ok, steps, policy_s, beside in rows:
        print(f"{task:28s} {partition:4s} {sec:8.4f} {sec / beside:8.1f} {ok:3d}/{args.episodes:<4d} {steps:6d} "
              f"{policy_s:9.4f}")
    median = statistics.median(per_step)
    print(f"median over {len(per_step)} episodes: {median:.1f} render units per evaluated step (policy "
          f"{args.policy}, format {args.format}, policy time excluded; target <= 4)")


if __name__ == "__main__":
    main()
