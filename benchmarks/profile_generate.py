"""Where a generated episode's time goes, per task: cProfile over the oracle episodes of benchmarks/generate.py,
each function's own time put in one bucket, in render units (RU) per episode.

    python benchmarks/profile_generate.py [--tasks all] [--episodes 3] [--render-unit ../shared/bench/render_unit.py]

Buckets (a function's own time, children excluded): render (getCameraImage, the frame's conversion and the
table backdrop's composite in world.py), physics (stepSimulation), queries (ray tests, poses, velocities, AABBs), textures (loadTexture),
meshes (collision/visual shape and body creation, resets), png (PNG encoding of the frames), pick (the pick-point
search's own Python), python (everything else: tasks, oracle, sampling, row building). The render unit is measured
in this same run before and after (its median). Profiling slows Python more than C, so the shares of python are
an upper bound; benchmarks/generate.py gives the unprofiled cost.
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import re
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from generate import DEFAULT_UNIT, render_unit  # noqa: E402

from vimagen.recorder import episode_row  # noqa: E402
from vimagen.sim.episode import run_episode  # noqa: E402
from vimagen.sim.partitions import PARTITION_TASKS  # noqa: E402
from vimagen.sim.tasks import TASKS  # noqa: E402
from vimagen.sim.world import World  # noqa: E402

BUCKETS = ("render", "physics", "queries", "textures", "meshes", "png", "pick", "python")
# PyBullet is called through BulletClient's functools.partial, which cProfile does not see: a call's time is the
# own time of the Python function making it. These functions do little besides those calls.
_OWN = {
    ("world.py", "_camera_image"): "render",  # getCameraImage and the frame's conversion
    ("world.py", "render"): "render",  # the table's backdrop composite
    ("world.py", "_floor"): "render", ("world.py", "_segm"): "render", ("world.py", "_rgb_segm"): "render",
    ("world.py", "_render"): "render",  # a lone-object frame
    ("world.py", "step"): "physics", ("effectors.py", "push"): "physics",  # stepSimulation
    ("world.py", "settle"): "queries", ("world.py", "surface_height"): "queries",
    ("world.py", "top_body_at"): "queries", ("world.py", "pose"): "queries", ("world.py", "set_pose"): "queries",
    ("effectors.py", "pick_place"): "queries",
    ("world.py", "_texture_id"): "textures",  # loadTexture: a texture file decoded into the client
    ("world.py", "add_object"): "meshes", ("world.py", "reset"): "meshes",
    ("world.py", "_render_lone"): "meshes",  # a lone-object render's scene (and its loadTexture), on a cache miss
    ("world.py", "remove_object"): "meshes",
    ("recorder.py", "encode_png"): "png",
    ("base.py", "pick_point"): "pick",  # its rayTestBatch calls and the scoring around them
}
_BUILTINS = {"imencode": "png", "getCameraImage": "render", "stepSimulation": "physics", "loadTexture": "textures"}


def bucket(func: tuple[str, int, str]) -> str:
    path, _, name = func
    builtin = re.search(r"(\w+)'?(?: of [^>]*)?>$", name) if name.startswith("<") else None
    if builtin and builtin.group(1) in _BUILTINS:
        return _BUILTINS[builtin.group(1)]
    return _OWN.get((Path(path).name, name), "python")


def profile_task(world: World, task: str, partition: str, episodes: int) -> tuple[dict[str, float], int]:
    run_episode(world, task, partition, 10_000)  # warm the caches, as benchmarks/generate.py does
    prof = cProfile.Profile()
    ok = 0
    prof.enable()
    for seed in range(episodes):
        ep = run_episode(world, task, partition, seed)
        if ep.success:
            episode_row(ep, {})
        ok += ep.success
    prof.disable()
    seconds = dict.fromkeys(BUCKETS, 0.0)
    for func, (_, _, tottime, _, _) in pstats.Stats(prof).stats.items():
        seconds[bucket(func)] += tottime
    return seconds, ok


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="all")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--render-unit", type=Path, default=DEFAULT_UNIT)
    args = ap.parse_args()
    tasks = list(TASKS) if args.tasks == "all" else args.tasks.split(",")
    units = [render_unit(args.render_unit)]
    world = World()
    rows = []
    for task in tasks:
        partition = "train" if task in PARTITION_TASKS["train"] else "L4"
        rows.append((task, *profile_task(world, task, partition, args.episodes)))
    units.append(render_unit(args.render_unit))
    unit = statistics.median(units)
    print(f"render unit: {unit * 1000:.2f} ms (median of {units}); RU per episode, own time per bucket (cProfile)")
    print(f"{'task':26s} " + " ".join(f"{b:>8s}" for b in BUCKETS) + f" {'total':>8s}")
    totals = dict.fromkeys(BUCKETS, 0.0)
    for task, seconds, ok in rows:
        per = {b: seconds[b] / args.episodes / unit for b in BUCKETS}
        for b in BUCKETS:
            totals[b] += per[b] / len(rows)
        print(f"{task:26s} " + " ".join(f"{per[b]:8.1f}" for b in BUCKETS) + f" {sum(per.values()):8.1f}")
    print(f"{'mean over tasks':26s} " + " ".join(f"{totals[b]:8.1f}" for b in BUCKETS)
          + f" {sum(totals.values()):8.1f}")


if __name__ == "__main__":
    main()
