"""Cheap facts of VIMA-Bench's look that our frames must share (benchmarks/fidelity.py measures the rest)."""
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
