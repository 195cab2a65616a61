"""Oracle success rate per task and partition.

    python benchmarks/oracle_success.py [--tasks all] [--partitions train,L1,L2,L3,L4] [--seeds 100] [--workers 2]

Runs the oracle on `--seeds` consecutive seeds (from each partition's default first seed) of every task that the
partition defines, and prints successes and the failure reasons seen.
"""
from __future__ import annotations

import argparse
import collections
from concurrent.futures import ProcessPoolExecutor

from vimagen.sim.partitions import DEFAULT_SEED, PARTITION_TASKS, PARTITIONS

_WORLD = None


def _run(job: tuple[str, str, int]) -> tuple[str, str, bool, str | None]:
    global _WORLD
    from vimagen.sim.episode import run_episode
    from vimagen.sim.world import World

    if _WORLD is None:
        _WORLD = World()
    task, partition, seed = job
    ep = run_episode(_WORLD, task, partition, seed)
    return task, partition, ep.success, ep.failure


def main() -> None:
    from vimagen.sim.tasks import TASKS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="all")
    ap.add_argument("--partitions", default=",".join(PARTITIONS))
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    wanted = set(TASKS) if args.tasks == "all" else set(args.tasks.split(","))
    jobs = [(t, p, DEFAULT_SEED[p] + s) for p in args.partitions.split(",") for t in PARTITION_TASKS[p]
            if t in wanted and t in TASKS for s in range(args.seeds)]
    ok = collections.Counter()
    reasons: dict[tuple, collections.Counter] = collections.defaultdict(collections.Counter)
    with ProcessPoolExecutor(args.workers) as pool:
        for task, partition, success, failure in pool.map(_run, jobs, chunksize=4):
            ok[(task, partition)] += success
            if not success:
                reasons[(task, partition)][failure] += 1
    keys = sorted({(t, p) for t, p, _ in jobs}, key=lambda k: (k[0], PARTITIONS.index(k[1])))
    print(f"{'task':28s} {'partition':9s} {'success':>9s}  failures")
    for key in keys:
        why = "; ".join(f"{n}x {r}" for r, n in reasons[key].most_common(3))
        print(f"{key[0]:28s} {key[1]:9s} {ok[key]:4d}/{args.seeds:<4d}  {why}")


if __name__ == "__main__":
    main()
