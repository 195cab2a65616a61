"""Texture fidelity: every texture VIMA-Bench was measured with, rendered on flat objects in our top view, its mean
RGB against VIMA's (`textures` in shared/reference/vimabench-measured.json).

    python benchmarks/fidelity_textures.py [--reference PATH] [--json OUT] [--sheets DIR] [--scenes SEEDS]

VIMA's figure is the median, over the object instances wearing a texture, of each object's mean RGB in the top view
of a first observation (lighting included, objects of >= 20 visible pixels). Ours is measured the same way with the
scene's own renderer (World, top camera): the texture is put on each shape that wears it in the L1 pools VIMA's side
was measured on (the dragged shapes for TEXTURE_SET_1, the bases for TEXTURE_SET_2, both for the rest), at yaw 0 on
the bare table, and the median of their mean RGBs is compared with VIMA's. Our shapes map texture coordinates as
VIMA's meshes do (shapes.py), so a shape shows the same part of the pattern as in VIMA.
Delta is the Euclidean distance in RGB; the target is delta <= 12. `texture_rows()` is what benchmarks/fidelity.py
folds into its table. `--sheets DIR` also writes one PNG per texture family: each texture on six shapes in our
top view, enlarged four times (docs/fidelity/ holds them). `--scenes SEEDS` adds a cross-check measured exactly as
VIMA's side was: textures as they appear in the first observations of SEEDS episodes of every task.
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import cv2
import numpy as np

from vimagen.sim import textures as tx
from vimagen.sim.cameras import TOP
from vimagen.sim.partitions import SEEN_BASES, SEEN_DRAGGED_SHAPES
from vimagen.sim.world import World
from vimagen.writers import write_bytes_atomic, write_text_atomic

_REFERENCE = Path("shared") / "reference" / "vimabench-measured.json"
# shared/ beside the checkout, or further up (a worktree may sit a level deeper), as benchmarks/fidelity.py
REFERENCE = next(
    (d / _REFERENCE for d in Path(__file__).resolve().parents[1].parents if (d / _REFERENCE).is_file()),
    Path("..") / _REFERENCE,
)
TARGET = 12.0  # Euclidean RGB distance
MIN_PIXELS = 20  # as VIMA's measurement: objects with fewer visible pixels are left out
# The shapes of the L1 pools VIMA's side was measured on (its placement-generalization settings), each once: the
# dragged shapes in two rows of seven, the (larger) bases in a row of their own. A texture is measured on the shapes
# that wear it there: L1 draws dragged objects' textures from TEXTURE_SET_1 and bases' from TEXTURE_SET_2 (so the
# set-2 stripes are seen on bowls, frames, containers and squares), others (dark variants, L4-only pools) on both.
SHAPES = SEEN_DRAGGED_SHAPES + SEEN_BASES
_DRAGGED_AT = [(x, -0.42 + 0.14 * i) for x in (0.37, 0.63) for i in range(7)]
_BASES_AT = [(0.5, -0.375 + 0.25 * i) for i in range(4)]
_POSITIONS = _DRAGGED_AT  # for the crop sheets: up to 14 dragged shapes


def reference_textures(path: Path = REFERENCE) -> dict[str, tuple[int, int, int]]:
    """VIMA's top-view mean RGB per texture name, from the measured reference.

    Raises:
        FileNotFoundError: the reference file is missing (pass --reference).
    """
    if not path.exists():
        raise FileNotFoundError(f"VIMA-Bench reference {path} not found; pass --reference PATH")
    data = json.loads(path.read_text())["textures"]
    return {name: tuple(v["top_mean_rgb"]) for name, v in sorted(data.items())}


def _object_means(world: World, texture: str, placed: list[tuple[str, tuple[float, float]]]) -> list[np.ndarray]:
    world.reset()
    infos = [world.add_object(shape, texture, xy, yaw=0.0) for shape, xy in placed]
    rgb, segm = world.render(TOP)
    means = []
    for info in infos:
        mask = segm == info.obj_id
        if mask.sum() >= MIN_PIXELS:
            means.append(rgb[mask].astype(np.float64).mean(axis=0))
    return means


def shapes_for(texture: str) -> tuple[str, ...]:
    """The L1 shapes that wear `texture` in VIMA's scenes (see SHAPES)."""
    light = tx.light_name(texture)
    if light in tx.TEXTURE_SET_1 and not tx.is_dark(texture):
        return SEEN_DRAGGED_SHAPES
    if light in tx.TEXTURE_SET_2 and not tx.is_dark(texture):
        return SEEN_BASES
    return SHAPES


def top_view_mean(world: World, texture: str, shapes: tuple[str, ...] | None = None) -> tuple[float, float, float]:
    """Median over `shapes` (per channel, as VIMA's figure) of each object's mean RGB in the top view, the texture
    on all of them, at yaw 0. By default the shapes that wear it in VIMA's L1 scenes (`shapes_for`)."""
    shapes = shapes_for(texture) if shapes is None else shapes
    dragged = [s for s in shapes if s not in SEEN_BASES + ("pallet", "pan")]
    bases = [s for s in shapes if s not in dragged]
    if len(dragged) > len(_DRAGGED_AT) or len(bases) > len(_BASES_AT):
        raise ValueError(f"at most {len(_DRAGGED_AT)} dragged shapes and {len(_BASES_AT)} bases per measurement")
    means = _object_means(world, texture, list(zip(dragged, _DRAGGED_AT)))
    if bases:
        means += _object_means(world, texture, list(zip(bases, _BASES_AT)))
    return tuple(float(statistics.median(channel)) for channel in zip(*means, strict=True))


SHEET_SHAPES = ("hexagon", "cross", "round", "letter A", "heart", "block")
FAMILIES = {
    "plain": tuple(tx.PLAIN_COLOURS),
    "stripes": tx.STRIPES,
    "polka_dots": (*tx.POLKA_DOT_PAIRS, "polka dot"),
    "swirls": tx.SWIRLS,
    "paisleys": tx.PAISLEYS,
    "pictures": tuple(n for n in tx.PICTURES if n != "polka dot"),
    "dark": (
        "dark red",
        "dark blue",
        "dark red and yellow stripe",
        "dark yellow and green stripe",
        "dark red and green polka dot",
        "dark green and blue polka dot",
        "dark red swirl",
        "dark green swirl",
    ),
}
CROP = 34  # pixels around each object's centre in the top view
ZOOM = 4


def object_crops(world: World, texture: str, shapes: tuple[str, ...] = SHEET_SHAPES) -> np.ndarray:
    """The texture on each of `shapes` in our top view: CROP-pixel windows round each object, side by side."""
    world.reset()
    infos = [
        world.add_object(shape, texture, xy, yaw=0.0)
        for shape, xy in zip(shapes, _POSITIONS[: len(shapes)], strict=True)
    ]
    rgb, _ = world.render(TOP)
    crops = []
    for info in infos:
        col, row = (int(c) for c in TOP.pixel(*world.xy(info.obj_id)))
        crops.append(rgb[row - CROP // 2 : row + CROP // 2, col - CROP // 2 : col + CROP // 2])
    return np.hstack(crops)


def family_sheet(world: World, names: tuple[str, ...]) -> np.ndarray:
    """One labelled row of object crops per texture, enlarged ZOOM times (nearest neighbour: the real pixels)."""
    rows = []
    for name in names:
        strip = cv2.resize(object_crops(world, name), None, fx=ZOOM, fy=ZOOM, interpolation=cv2.INTER_NEAREST)
        label = np.full((18, strip.shape[1], 3), 255, np.uint8)
        cv2.putText(label, name, (4, 13), cv2.FONT_HERSHEY_PLAIN, 1.0, (0, 0, 0), 1, cv2.LINE_AA)
        rows.append(np.vstack([label, strip]))
    return np.vstack(rows)


def write_sheets(out: Path, world: World | None = None) -> list[Path]:
    """Write ``<family>.png`` per texture family into `out` (our renders only)."""
    own = world is None
    world = world or World()
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    try:
        for family, names in FAMILIES.items():
            path = out / f"{family}.png"
            png = cv2.imencode(".png", cv2.cvtColor(family_sheet(world, names), cv2.COLOR_RGB2BGR))[1]
            write_bytes_atomic(path, png.tobytes())
            paths.append(path)
    finally:
        if own:
            world.close()
    return paths


def scene_texture_means(world: World, seeds: int) -> dict[str, tuple[tuple[int, int, int], int]]:
    """VIMA's own measurement on our scenes: for the first observation of `seeds` episodes of every task (L1, or L4
    for the L4-only tasks), the median over object instances of each object's top-view mean RGB, per texture, with
    the number of instances. A cross-check of `texture_rows`: scenes hold few instances of most textures."""
    from collections import defaultdict

    from vimagen.sim.episode import make_task
    from vimagen.sim.partitions import PARTITION_TASKS
    from vimagen.sim.tasks import TASKS, SceneError

    means = defaultdict(list)
    for task in TASKS:
        for seed in range(seeds):
            t = make_task(world, task, "L1" if task in PARTITION_TASKS["L1"] else "L4", seed)
            try:
                t.reset()
            except SceneError:
                continue
            world.settle()
            rgb, segm = world.render(TOP)
            for info in world.objects:
                mask = segm == info.obj_id
                if mask.sum() >= MIN_PIXELS:
                    means[info.texture].append(rgb[mask].astype(np.float64).mean(axis=0))
    return {
        name: (tuple(round(float(c)) for c in np.median(np.asarray(m), axis=0)), len(m))
        for name, m in sorted(means.items())
    }


def texture_rows(reference: Path = REFERENCE, world: World | None = None) -> list[dict]:
    """One row per texture of the reference: {"check", "ours", "vima", "delta", "target", "ok"}."""
    own = world is None
    world = world or World()
    try:
        rows = []
        for name, vima in reference_textures(reference).items():
            ours = top_view_mean(world, name)
            delta = float(np.linalg.norm(np.subtract(ours, vima)))
            rows.append(
                {
                    "check": f"texture {name}",
                    "ours": tuple(round(c) for c in ours),
                    "vima": vima,
                    "delta": round(delta, 1),
                    "target": f"<= {TARGET:g}",
                    "ok": delta <= TARGET,
                }
            )
        return rows
    finally:
        if own:
            world.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reference", type=Path, default=REFERENCE, help="vimabench-measured.json")
    parser.add_argument("--json", type=Path, help="also write the rows here")
    parser.add_argument("--sheets", type=Path, help="also write one crop sheet per texture family here (PNG)")
    parser.add_argument(
        "--scenes",
        type=int,
        default=0,
        metavar="SEEDS",
        help="also survey the first observation of SEEDS episodes per task, as VIMA's side was measured",
    )
    args = parser.parse_args()
    try:
        rows = texture_rows(args.reference)
    except FileNotFoundError as e:
        raise SystemExit(f"error: {e}") from None
    print(f"{'check':40s} {'ours':>17s} {'vima':>17s} {'delta':>6s}  target  ok")
    for r in rows:
        ours, vima = ",".join(map(str, r["ours"])), ",".join(map(str, r["vima"]))
        print(
            f"{r['check']:40s} {ours:>17s} {vima:>17s} {r['delta']:6.1f}  {r['target']:6s}  {'ok' if r['ok'] else 'FAIL'}"
        )
    deltas = [r["delta"] for r in rows]
    failed = [r["check"].removeprefix("texture ") for r in rows if not r["ok"]]
    print(
        f"\n{len(rows)} textures: max delta {max(deltas):.1f}, median {statistics.median(deltas):.1f}; "
        f"{len(rows) - len(failed)} within {TARGET:g}" + (f"; over: {', '.join(failed)}" if failed else "")
    )
    if args.scenes:
        world = World()
        scenes = scene_texture_means(world, args.scenes)
        world.close()
        print(f"\nin our scenes ({args.scenes} episodes per task; median over object instances, n of them):")
        print(f"{'texture':34s} {'scenes':>13s} {'n':>3s} {'vima':>13s} {'delta':>6s}")
        for r in rows:
            name = r["check"].removeprefix("texture ")
            if name in scenes:
                mean, n = scenes[name]
                d = float(np.linalg.norm(np.subtract(mean, r["vima"])))
                print(
                    f"{name:34s} {','.join(map(str, mean)):>13s} {n:3d} {','.join(map(str, r['vima'])):>13s} {d:6.1f}"
                )
    if args.json:
        write_text_atomic(args.json, json.dumps(rows, indent=1))
    if args.sheets:
        print("sheets:", ", ".join(str(p) for p in write_sheets(args.sheets)))


if __name__ == "__main__":
    main()
