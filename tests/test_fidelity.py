"""Cheap facts of VIMA-Bench's look that our frames must share (benchmarks/fidelity.py measures the rest)."""
import math

import numpy as np
import pytest

from vimagen.sim.episode import make_task
from vimagen.sim.world import FIRST_OBJECT_ID, PLANE_ID

# VIMA-Bench's values (shared/reference/vimabench-measured.json, "scene")
BACKGROUND_RGB = 239
TABLE_RGB = 47
RED_TOP = (239, 81, 83)
BLUE_TOP = (73, 113, 156)


@pytest.mark.parametrize("task, end_effector, first_id", [
    ("visual_manipulation", "suction", 5), ("sweep_without_touching", "spatula", 4)])
def test_floor_is_grey_id_0_and_objects_start_at_vimas_id(world, task, end_effector, first_id):
    t = make_task(world, task, "L1", 0)
    assert t.end_effector == end_effector and FIRST_OBJECT_ID[end_effector] == first_id
    t.reset()
    assert min(o.obj_id for o in world.objects) == first_id
    obs = world.observe()
    for rgb, segm in ((obs.rgb_front, obs.segm_front), (obs.rgb_top, obs.segm_top)):
        floor = segm == PLANE_ID
        assert floor.any() and (np.abs(rgb[floor].astype(int) - BACKGROUND_RGB) <= 1).all()
        assert set(np.unique(segm)) <= {PLANE_ID, 1} | {o.obj_id for o in world.objects}
    assert obs.segm_front[0].tolist() == [PLANE_ID] * 256, "the top band of the front view is floor"


def test_lighting_matches_vimas_plain_colours_and_table(world):
    world.reset()
    red = world.add_object("block", "red", (0.5, -0.2), yaw=0.0)
    blue = world.add_object("block", "blue", (0.5, 0.2), yaw=0.0)
    obs = world.observe()
    for info, want in ((red, RED_TOP), (blue, BLUE_TOP)):
        got = np.median(obs.rgb_top[obs.segm_top == info.obj_id], axis=0)
        assert np.abs(got - want).max() <= 5, (info.texture, got)
    table = np.median(obs.rgb_top[obs.segm_top == 1], axis=0)
    assert np.abs(table - TABLE_RGB).max() <= 5


def test_object_assets_stay_on_white(world):
    world.reset()
    info = world.add_object("letter A", "red", (0.5, 0.0))
    asset = world.render_object_asset(info)
    for rgb, segm in ((asset.rgb_front, asset.segm_front), (asset.rgb_top, asset.segm_top)):
        assert (rgb[segm == 255] == 255).all() and (segm == info.obj_id).any()


def test_bowl_asset_sits_where_vimas_off_centre_bowl_does(world):
    world.reset()
    info = world.add_object("bowl", "red", (0.5, 0.0))
    asset = world.render_object_asset(info)
    rows, cols = np.nonzero(asset.segm_front == info.obj_id)
    assert abs(cols.mean() - 117) <= 3 and abs(rows.mean() - 67) <= 3  # VIMA's front centroid (col, row)
    obs = world.observe()
    rows, cols = np.nonzero(obs.segm_top == info.obj_id)  # the scene's bowl is not moved
    assert abs(cols.mean() - 128) <= 3


def test_lone_object_renders_do_not_depend_on_the_renders_before(world, monkeypatch):
    """The studio client keeps its textures and takes the last object out instead of resetting: a lone object
    must draw the same as in a studio never used, also across the periodic reset."""
    from vimagen.sim import world as world_module
    from vimagen.sim.world import World

    monkeypatch.setattr(world_module, "STUDIO_RESET_EVERY", 3)
    world.reset()
    infos = [world.add_object(shape, texture, (0.5, y)) for shape, texture, y in (
        ("letter A", "red", -0.3), ("bowl", "blue", -0.1), ("heart", "red", 0.1), ("star", "green", 0.3))]
    scales = [(1.0 + 0.05 * k,) * 3 for k in range(6)]  # a new size each time: no render comes from the cache
    used = [world.render_object_asset(info, scale=scale) for info, scale in zip(infos + infos[:2], scales)]
    for info, scale, got in zip(infos + infos[:2], scales, used):
        fresh = World()
        try:
            fresh.reset()
            same = fresh.add_object(info.shape, info.texture, (0.5, 0.0))
            want = fresh.render_object_asset(same, scale=scale)
        finally:
            fresh.close()
        assert np.array_equal(got.rgb_front, want.rgb_front) and np.array_equal(got.rgb_top, want.rgb_top)
        assert np.array_equal(got.segm_front == info.obj_id, want.segm_front == same.obj_id)


# VIMA's median top-view pixel count of each shape in its scenes (vimabench-measured.json, "shapes")
VIMA_SCENE_TOP_PX = {
    "L-shaped block": 297, "block": 310, "bowl": 1984, "container": 1653, "cross": 435, "diamond": 364,
    "flower": 470, "frame": 385, "heart": 436, "hexagon": 479, "letter A": 267, "letter E": 269, "letter G": 323,
    "letter M": 413, "letter R": 312, "letter T": 375, "letter V": 246, "pallet": 1606, "pan": 1572,
    "pentagon": 440, "ring": 374, "round": 454, "shorter block": 309, "small block": 56, "square": 1913,
    "star": 304, "triangle": 290,
}


def test_shapes_cover_vimas_area_in_the_top_view(world):
    """Each shape alone on the table, median over a few yaws (edges alias at one yaw), within 10 % of VIMA's."""
    ratios = {}
    for shape, want in VIMA_SCENE_TOP_PX.items():
        world.reset()
        counts = []
        for yaw in (0.3, 1.1, 2.0):
            info = world.add_object(shape, "red", (0.5, 0.0), yaw=yaw)
            counts.append(int((world.observe().segm_top == info.obj_id).sum()))
            world.remove_object(info.obj_id)
        ratios[shape] = round(float(np.median(counts)) / want, 3)
    assert all(0.9 <= r <= 1.1 for r in ratios.values()), ratios


def test_twist_turns_30_to_150_degrees_clockwise(world):
    from vimagen.sim.episode import run_episode
    from vimagen.sim.tasks.twist import ANGLES

    assert ANGLES == (30, 60, 90, 120, 150)
    for seed in range(4):
        ep = run_episode(world, "twist", "L1", seed)
        assert ep.success and ep.task_info["angle_in_degree"] in ANGLES
        for action in ep.actions:  # the oracle's shortest turn is the drawn clockwise one
            assert -150.5 <= math.degrees(action.delta_yaw) <= -29.5


def test_visual_manipulation_distractor_is_a_base_shape_in_a_fifth_of_scenes(world):
    from vimagen.sim.shapes import SHAPES

    n, base_type = 60, 0
    for seed in range(n):
        make_task(world, "visual_manipulation", "L1", seed).reset()
        distractor = next(o for o in world.objects if o.role == "distractor")
        base_type += SHAPES[distractor.shape].category == "base"
    assert 0.08 <= base_type / n <= 0.4


@pytest.mark.parametrize("task, partition", [("visual_manipulation", "L1"), ("novel_noun", "L1")])
def test_oracle_turns_the_object_to_the_bases_yaw(world, task, partition):
    from vimagen.sim.episode import run_episode
    from vimagen.sim.shapes import SHAPES
    from vimagen.sim.tasks.base import angle_diff

    turned = 0
    for seed in range(3):
        ep = run_episode(world, task, partition, seed)
        assert ep.success
        dragged = next(o for o in ep.objects if o.role == "dragged")
        base = next(o for o in ep.objects if o.role == "base")
        period = SHAPES[dragged.shape].symmetry
        assert abs(angle_diff(dragged.pose_after.yaw, base.pose_before.yaw, period)) < math.radians(15)
        turned += any(abs(a.delta_yaw) > 1e-3 for a in ep.actions)
    assert turned >= 2
