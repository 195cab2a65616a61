"""Generation at scale: episodes/s with 1 and 2 local workers, seconds per episode per task, the predicted wall
time of `vimagen generate --tasks all --n 8000`, and each worker's resident memory over the run.

    python benchmarks/scale.py [--tasks all] [--episodes 1000] [--workers 1,2] [--unit-size 10] [--target 8000]

Each worker count generates the same `--episodes` episodes (spread over the tasks) through the real pipeline
(spawned worker processes, Parquet shards, manifest) into a temporary directory; wall time includes starting the
workers. Seconds per episode per task are the 1-worker run's unit seconds (scene, physics, rendering, PNG, row,
Parquet, failed seeds included) over its episodes. The prediction for `--target` episodes over every task of the
partition gives tasks not registered yet the mean cost of those measured. Memory: every worker reports its
resident set after each episode; the figures are its peak, and the highest value over its first and over its last
hundred episodes. On a machine shared with other work the timings are noisy: the CPU columns (the workers' own
CPU seconds) tell contention from scaling, and the "idle cores" prediction is the one to compare across machines.
"""
from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from vimagen.generation.backends import LocalBackend
from vimagen.generation.generate import run_job
from vimagen.generation.job import EpisodeDone, Job, episodes_per_task
from vimagen.recorder import GenerationConfig
from vimagen.sim.partitions import DEFAULT_SEED, PARTITION_TASKS
from vimagen.sim.tasks import TASKS

MB = 2 ** 20


def run(tasks: tuple[str, ...], partition: str, episodes: int, workers: int, unit_size: int) -> dict:
    job = Job(GenerationConfig(tasks, partition, episodes, DEFAULT_SEED[partition]), unit_size)
    rss: dict[int, list[int]] = defaultdict(list)

    def on_event(event) -> None:
        if isinstance(event, EpisodeDone):
            rss[event.worker].append(event.rss)

    with tempfile.TemporaryDirectory(prefix="vimagen-scale-") as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        manifest = run_job(Path(tmp) / "out", job, LocalBackend(workers, in_process=False), on_event=on_event)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers, joined by now
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    per_task: dict[str, list[float]] = defaultdict(lambda: [0.0, 0, 0])
    for rec in manifest.units.values():
        t = per_task[rec.task]
        t[0] += rec.seconds
        t[1] += rec.episodes
        t[2] += rec.seeds_tried
    return {"wall": wall, "cpu": cpu, "episodes": manifest.episodes, "rss": dict(rss), "per_task": dict(per_task),
            "load": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="all")
    ap.add_argument("--partition", default="train")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--unit-size", type=int, default=10, help="small units keep the last worker's tail short")
    ap.add_argument("--target", type=int, default=8000, help="episodes of the run to predict")
    args = ap.parse_args()
    wanted = PARTITION_TASKS[args.partition]
    tasks = tuple(t for t in wanted if t in TASKS) if args.tasks == "all" else tuple(args.tasks.split(","))
    counts = [int(w) for w in args.workers.split(",")]
    results = {w: run(tasks, args.partition, args.episodes, w, args.unit_size) for w in counts}

    base = results[counts[0]]
    base_rate = base["episodes"] / base["wall"] / counts[0]
    print(f"{args.episodes} episodes over {len(tasks)} tasks, units of {args.unit_size}, {os.cpu_count()} cores")
    print("efficiency: ep/s over (workers x the first row's ep/s per worker); CPU/wall: cores the workers got "
          "(below the worker count when other work holds cores); load: 1-min load average after the run")
    print(f"{'workers':>7s} {'wall s':>8s} {'ep/s':>7s} {'efficiency':>10s} {'CPU s':>7s} {'CPU/wall':>8s} "
          f"{'CPU s/ep':>8s} {'load':>5s}")
    for w, r in results.items():
        rate = r["episodes"] / r["wall"]
        print(f"{w:7d} {r['wall']:8.1f} {rate:7.2f} {rate / (w * base_rate):10.2f} {r['cpu']:7.1f} "
              f"{r['cpu'] / r['wall']:8.2f} {r['cpu'] / r['episodes']:8.3f} {r['load']:5.1f}")

    print(f"\nseconds per episode per task ({counts[0]} worker):")
    cost = {}
    for task in tasks:
        seconds, eps, tried = base["per_task"][task]
        cost[task] = seconds / eps
        print(f"  {task:28s} {cost[task]:7.3f} s  oracle success {eps}/{tried}")
    mean = statistics.mean(cost.values())
    missing = [t for t in wanted if t not in cost]
    share = episodes_per_task(args.target, wanted)
    cpu = sum(n * cost.get(t, mean) for t, n in share.items())
    print(f"  mean {mean:.3f} s; {len(missing)} task(s) of {args.partition} not measured, priced at the mean"
          f"{': ' + ', '.join(missing) if missing else ''}")
    for w, r in results.items():
        eff = r["episodes"] / r["wall"] / (w * base_rate)
        idle = r["cpu"] / r["episodes"] * args.target / w
        print(f"predicted `vimagen generate --tasks all --n {args.target}` with {w} worker(s): "
              f"{cpu / (w * eff) / 60:.1f} min at the measured efficiency {eff:.2f} ({cpu:.0f} worker-s); "
              f"{idle / 60:.1f} min with {w} idle core(s) (its CPU s/ep)")

    print("\nresident memory per worker (MB): peak, max over its first 100 and last 100 episodes, growth")
    for w, r in results.items():
        for worker, samples in sorted(r["rss"].items()):
            first, last = max(samples[:100]) / MB, max(samples[-100:]) / MB
            print(f"  {w} worker(s), worker {worker}: {len(samples)} episodes, peak {max(samples) / MB:.0f}, "
                  f"first {first:.0f}, last {last:.0f}, growth {100 * (last - first) / first:+.1f}%")


if __name__ == "__main__":
    main()
