"""`vimagen report` on an evaluation of 1,000 episodes: seconds to write the site, and to resume it.

    python benchmarks/report.py [--episodes 1000] [--record policy|full] [--work DIR]

Evaluating 1,000 episodes takes minutes, so the input is built from a small real run: `vimagen eval --policy oracle`
on four tasks (one- and multi-step: visual_manipulation, rotate, follow_order, rearrange) with 5 episodes each,
whose records are repeated, each copy given the seed (episode id, request ids) of the next episode of a larger
plan, into the shards and eval.json that `vimagen eval` would write for --episodes N/4 (hashes and all): what the
report reads is byte for byte such a run's shape. Then the report is timed writing every page (a fresh site), and
again on the finished site (the resume, which reads only the small columns). Prints both and the pages per
second; the target is 1,000 episodes under a minute.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

from vimagen.evaluation.records import EVAL_SCHEMA
from vimagen.evaluation.run import EVAL_META, KIND, EvalConfig, plan
from vimagen.recorder import ParquetShardWriter, file_sha256, write_json_atomic
from vimagen.records import episode_id

TASKS = ("visual_manipulation", "rotate", "follow_order", "rearrange")
SMALL = 5  # episodes per task of the real run


def small_run(out: Path, record: str) -> None:
    cmd = ["vimagen", "eval", "--policy", "oracle", "--partitions", "L1", "--tasks", ",".join(TASKS), "--episodes",
           str(SMALL), "--record", record, "--workers", "2", "--out", str(out)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)


def repeated_run(small: Path, out: Path, episodes: int) -> int:
    """An evaluation directory of `episodes` (rounded to the tasks) made of the small run's rows, reseeded."""
    import json

    meta = json.loads((small / EVAL_META).read_text())
    config = EvalConfig.from_dict({**meta["config"], "episodes": episodes // len(TASKS)})
    rows: dict[str, list[dict]] = {}
    for shard in sorted(small.glob("*.parquet")):
        for row in pq.read_table(shard).to_pylist():
            rows.setdefault(row["task"], []).append(row)
    outputs = {}
    out.mkdir(parents=True)
    for unit in plan(config):
        with ParquetShardWriter(out / unit.shard_name, EVAL_SCHEMA, 8) as writer:
            for seed in unit.seeds:
                row = dict(rows[unit.task][(seed - config.first_seed) % SMALL])
                row["seed"], row["episode_id"] = seed, episode_id(unit.task, unit.partition, seed)
                row["step_records"] = [{**s, "request_id": f"{row['episode_id']}_{k}"}
                                       for k, s in enumerate(row["step_records"])]
                writer.write_row(row)
        path = out / unit.shard_name
        outputs[unit.shard_name] = {"bytes": path.stat().st_size, "sha256": file_sha256(path)}
    write_json_atomic(out / EVAL_META, {"kind": KIND, "config": config.to_dict(), "complete": True,
                                        "outputs": outputs, "shards": sorted(outputs),
                                        "episodes": config.episodes * len(TASKS)})
    return config.episodes * len(TASKS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--record", default="policy", choices=("policy", "full"), help="vimagen eval --record")
    ap.add_argument("--work", type=Path, help="where to build the input and the site (default: a temporary folder)")
    args = ap.parse_args()
    from vimagen.report import write_report

    with tempfile.TemporaryDirectory(prefix="vimagen-report-bench-") as tmp:
        work = args.work or Path(tmp)
        small, run, site = work / "small", work / "run", work / "site"
        small_run(small, args.record)
        n = repeated_run(small, run, args.episodes)
        t0 = time.perf_counter()
        done = write_report(run, site)
        fresh = time.perf_counter() - t0
        t0 = time.perf_counter()
        again = write_report(run, site)
        resumed = time.perf_counter() - t0
        files = sum(1 for p in site.rglob("*") if p.is_file())
        size = sum(p.stat().st_size for p in site.rglob("*") if p.is_file())
    assert done.written == n and again.written == 0, (done, again)
    print(f"vimagen report of an evaluation of {n} episodes (--record {args.record}, tasks {', '.join(TASKS)}): "
          f"{fresh:.1f} s for every page ({n / fresh:.0f} episodes/s; {files} files, {size / 2**20:.0f} MiB), "
          f"{resumed:.1f} s to resume the finished site (target: 1,000 episodes under 60 s)")


if __name__ == "__main__":
    sys.exit(main())
