"""Conversion speed and memory, and the round trip (answers parsed back and replayed in the simulator).

    python benchmarks/convert.py [--dataset DIR | --n 400] [--format d-inbc] [--workers 2] [--roundtrip]
    python benchmarks/convert.py --n 650 --start-methods [--repeats 3]

Speed: runs `vimagen convert` as a child process on the dataset (generating one with `vimagen generate --tasks
all --n N` first when none is given), measures its wall time and the peak resident memory of its whole process
tree (parent and workers together, sampled from /proc every 10 ms), and scales the time linearly to 8,000
episodes (from the cost per episode beyond the fixed start-up, measured by also converting one shard alone).
Memory does not grow with the dataset: each worker holds one shard at a time.

Round trip (--roundtrip): every episode is replayed twice with `run_episode`, once with its recorded actions
(the simulator's own repeatability) and once with the actions parsed back from its D-inBC answers (LLaRA's
rounding: pixels truncated, three decimals, whole degrees). Failures of the second replay in which a parsed
pick point lands on another body than the recorded one are counted apart: the oracle picked at the very edge
of the object, so a pixel of rounding loses the grip.

Start methods (--start-methods): the whole conversion, start-up included, with the pool's workers forked,
spawned, and forked from the preloaded forkserver (what `vimagen convert` uses), in turn; medians and their ratio
to the forked pool.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from converters.formats import D_INBC
from converters.meta import ConversionMeta

TARGET_EPISODES = 8000


def tree_rss(root: int) -> int:
    """Resident bytes of `root` and all its descendants."""
    children: dict[int, list[int]] = {}
    rss: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            pid, ppid, pages = int(entry), int(fields[1]), int(fields[21])
        except (OSError, IndexError, ValueError):
            continue
        children.setdefault(ppid, []).append(pid)
        rss[pid] = pages * os.sysconf("SC_PAGE_SIZE")
    total, todo = 0, [root]
    while todo:
        pid = todo.pop()
        total += rss.get(pid, 0)
        todo.extend(children.get(pid, []))
    return total


def run_measured(cmd: list[str]) -> tuple[float, int]:
    """Wall seconds and peak tree RSS (bytes) of a command."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    peak = 0
    while proc.poll() is None:
        peak = max(peak, tree_rss(proc.pid))
        time.sleep(0.01)
    seconds = time.perf_counter() - t0
    output = proc.stdout.read()
    if proc.returncode != 0:
        sys.exit(f"command failed ({proc.returncode}): {' '.join(cmd)}\n{output}")
    return seconds, peak


def vimagen(*args: str, start_method: str | None = None) -> list[str]:
    if start_method is None:
        return [sys.executable, "-c", "from vimagen.cli import app; app()", *args]
    # the pool's start method (converters.pool), set in the child before the command runs
    code = "import sys, converters.pool as c; c.START_METHOD = sys.argv.pop(1); from vimagen.cli import app; app()"
    return [sys.executable, "-c", code, start_method, *args]


def ensure_dataset(args) -> Path:
    if args.dataset:
        return Path(args.dataset)
    path = Path(args.cache) / f"bench-convert-{args.n}"
    if not (path / "meta.json").exists():
        print(f"generating {args.n} episodes into {path} ...", flush=True)
        subprocess.run(
            vimagen("generate", "--tasks", "all", "--n", str(args.n), "--out", str(path)),
            check=True,
            stdout=subprocess.DEVNULL,
        )
    return path


def convert_once(dataset: Path, args, start_method: str | None = None) -> tuple[Path, dict, float, int]:
    out = Path(tempfile.mkdtemp(prefix="bench-convert-")) / args.format
    seconds, peak = run_measured(
        vimagen(
            "convert",
            str(dataset),
            "--format",
            args.format,
            "--out",
            str(out),
            "--workers",
            str(args.workers),
            start_method=start_method,
        )
    )
    return out, ConversionMeta.read(out), seconds, peak


def start_methods(dataset: Path, args) -> None:
    """The whole conversion (start-up included) with the pool's workers forked, spawned, and forked from the
    forkserver (the default), `--repeats` times in turn; medians and their ratio to the forked pool."""
    import shutil
    import statistics

    methods = ("fork", "spawn", "forkserver")
    times: dict[str, list[float]] = {m: [] for m in methods}
    for _ in range(args.repeats):
        for method in methods:
            out, meta, seconds, _ = convert_once(dataset, args, method)
            times[method].append(seconds)
            shutil.rmtree(out.parent, ignore_errors=True)
    fork = statistics.median(times["fork"])
    print(f"{meta.get('episodes')} episodes, format {args.format}, {args.workers} workers, median of {args.repeats} "
          "runs each (start-up included):")
    for method in methods:
        median = statistics.median(times[method])
        print(f"  {method:10s} {median:6.2f} s  {median / fork:5.2f}x the forked pool  "
              f"(runs: {', '.join(f'{t:.2f}' for t in times[method])})")


def speed(dataset: Path, args) -> Path:
    """Convert the whole dataset and its first shard alone; the difference gives the cost per episode without
    the fixed start-up (imports, process pool), from which the time for 8,000 episodes is extrapolated."""
    out, meta, seconds, peak = convert_once(dataset, args)
    _, meta1, seconds1, _ = convert_once(min(dataset.glob("*.parquet")), args)
    episodes, episodes1 = meta.get("episodes"), meta1.get("episodes")
    per_episode = max(seconds - seconds1, 0.0) / max(episodes - episodes1, 1)
    scaled = seconds1 + per_episode * (TARGET_EPISODES - episodes1)
    print(f"format {args.format}, {args.workers} workers, {os.cpu_count()} cores")
    print(
        f"  {episodes} episodes -> {meta.get('samples')} samples in {seconds:.2f} s (start-up included); "
        f"one shard of {episodes1} episodes: {seconds1:.2f} s"
    )
    print(
        f"  {1000 * per_episode:.2f} ms per episode beyond start-up; extrapolated to {TARGET_EPISODES} "
        f"episodes: {scaled:.1f} s (target <= 60 s)"
    )
    print(f"  peak RSS of the process tree (sum over processes): {peak / 2**20:.0f} MiB (target < 1536 MiB)")
    return out


def roundtrip(dataset: Path, converted: Path) -> None:
    import pyarrow.parquet as pq

    from converters.replay import read_answers, replay_answers
    from vimagen.records import Action
    from vimagen.sim.episode import run_episode
    from vimagen.sim.world import World

    answers = read_answers(converted)
    world = World()
    counts: dict[str, Counter] = {}
    t0 = time.perf_counter()
    for shard in sorted(dataset.glob("*.parquet")):
        table = pq.ParquetFile(shard).read(columns=["episode_id", "task", "partition", "seed", "actions"])
        for row in table.to_pylist():
            recorded = [Action.from_row(a) for a in row["actions"]]
            c = counts.setdefault(row["task"], Counter())
            c["episodes"] += 1

            def exact(state, recorded=recorded):
                i = len(state.actions)
                return recorded[i] if i < len(recorded) else None

            c["exact"] += run_episode(world, row["task"], row["partition"], row["seed"], policy=exact).success
            replay = replay_answers(world, row, answers[row["episode_id"]])
            c["parsed"] += replay.success
            c["edge_pick"] += replay.edge_pick
    world.close()
    total = sum(counts.values(), Counter())
    print(f"round trip over {total['episodes']} episodes ({time.perf_counter() - t0:.0f} s):")
    print(f"  {'task':<28} {'episodes':>8} {'exact':>7} {'parsed':>7} {'edge picks':>10}")
    for task, c in sorted(counts.items()) + [("all", total)]:
        n = c["episodes"]
        print(
            f"  {task:<28} {n:>8} {100 * c['exact'] / n:>6.1f}% {100 * c['parsed'] / n:>6.1f}% "
            f"{c['edge_pick']:>10}"
        )
    kept = total["episodes"] - total["edge_pick"]
    print(
        f"  parsed success without the edge picks: {100 * total['parsed'] / max(kept, 1):.1f}% of {kept}; "
        f"parsed / exact: {100 * total['parsed'] / max(total['exact'], 1):.1f}%"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", help="an episode dataset (default: generate --n episodes)")
    ap.add_argument("--n", type=int, default=400, help="episodes to generate when no --dataset is given")
    ap.add_argument("--cache", default="data", help="where generated benchmark datasets are kept")
    ap.add_argument("--format", default=D_INBC)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--roundtrip", action="store_true", help="also replay parsed answers (d-inbc)")
    ap.add_argument("--start-methods", action="store_true",
                    help="compare the pool's start methods (fork, spawn, forkserver) instead of the speed report")
    ap.add_argument("--repeats", type=int, default=3, help="--start-methods: runs of each")
    args = ap.parse_args()
    dataset = ensure_dataset(args)
    if args.start_methods:
        start_methods(dataset, args)
        return
    converted = speed(dataset, args)
    if args.roundtrip:
        if args.format != D_INBC:
            converted = speed(dataset, argparse.Namespace(**{**vars(args), "format": D_INBC}))
        roundtrip(dataset, converted)


if __name__ == "__main__":
    main()
