"""Every registered task: the oracle solves it, plausible wrong actions do not, seeds are reproducible."""
import math

import numpy as np
import pytest

from vimagen.recorder import episode_row
from vimagen.records import Action
from vimagen.sim import effectors
from vimagen.sim.episode import make_task, run_episode
from vimagen.sim.partitions import PARTITION_TASKS
from vimagen.sim.tasks import TASKS

CORE = ("visual_manipulation", "rotate", "follow_order", "sweep_without_exceeding")
SEEDS = (0, 1, 2, 3, 4)


@pytest.mark.parametrize("task", sorted(TASKS))
def test_oracle_solves(world, task):
    partition = "train" if task in PARTITION_TASKS["train"] else "L4"
    results = [run_episode(world, task, partition, s) for s in SEEDS]
    solved = sum(e.success for e in results)
    assert solved >= len(SEEDS) - 1, [(e.seed, e.failure) for e in results if not e.success]
    for e in results:
        assert len(e.observations) == len(e.actions) + 1
        assert e.prompt and e.prompt_assets
        names = {a.name for a in e.prompt_assets}
        for name in names:
            assert "{" + name + "}" in e.prompt


@pytest.mark.parametrize("task", CORE)
def test_same_seed_same_bytes(world, task):
    from vimagen.sim.world import World

    first = episode_row(run_episode(world, task, "train", 7), {})
    run_episode(world, "rotate", "train", 3)  # another episode in between must not matter
    again = episode_row(run_episode(world, task, "train", 7), {})
    fresh_world = World()
    try:
        fresh = episode_row(run_episode(fresh_world, task, "train", 7), {})
    finally:
        fresh_world.close()
    assert first == again == fresh
    other = episode_row(run_episode(world, task, "train", 8), {})
    assert other["observations"] != first["observations"]


def _start(world, task, seed):
    t = make_task(world, task, "train", seed)
    t.reset()
    world.settle()
    return t


def _act(world, t, action):
    moved = effectors.execute(world, action, t.end_effector)
    t.after_action(action, moved)
    return t.evaluate()


def test_visual_manipulation_distractor_into_base_fails(world):
    for seed in range(10):  # a scene whose distractor is not a (fixed) base-type shape
        t = _start(world, "visual_manipulation", seed)
        distractor = next(o for o in world.objects if o.role == "distractor")
        if world.is_movable(distractor.obj_id):
            break
    base = next(o for o in world.objects if o.role == "base")
    status = _act(world, t, t.place_action(distractor.obj_id, world.xy(base.obj_id)))
    assert not status.success and status.failure and "distractor" in status.failure


def test_visual_manipulation_nothing_done_is_not_success(world):
    t = _start(world, "visual_manipulation", 1)
    dragged = next(o for o in world.objects if o.role == "dragged")
    # Put the right object somewhere that is not the base.
    status = _act(world, t, t.place_action(dragged.obj_id, world.xy(dragged.obj_id) + np.array([0.0, 0.0])))
    assert not status.success


@pytest.mark.parametrize("seed", [0, 1])
def test_rotate_wrong_angle_fails(world, seed):
    t = _start(world, "rotate", seed)
    dragged = next(o for o in world.objects if o.role == "dragged")
    angle = math.radians(t.info["angle_in_degree"])
    wrong = world.pose(dragged.obj_id).yaw + angle  # counter-clockwise instead of clockwise
    status = _act(world, t, t.place_action(dragged.obj_id, world.xy(dragged.obj_id), wrong))
    assert not status.success
    right = world.pose(dragged.obj_id).yaw - 2 * angle
    status = _act(world, t, t.place_action(dragged.obj_id, world.xy(dragged.obj_id), right))
    assert status.success


def test_follow_order_wrong_order_fails(world):
    t = _start(world, "follow_order", 0)
    second = t.stages[1][0]
    status = _act(world, t, t.place_action(second.obj_id, t._target_xy(second)))
    first = t.stages[0][0]
    if first.obj_id == second.obj_id and t.goal_reached(first):
        pytest.skip("this seed's second move also completes the first")
    assert status.failure and "order" in status.failure


def test_sweep_distractor_into_zone_fails(world):
    t = _start(world, "sweep_without_exceeding", 0)
    distractor = t.distractors[0]
    x0, x1, y0, y1 = t.zone
    start = world.xy(distractor.obj_id)
    action = Action(tuple(start), ((x0 + x1) / 2, (y0 + y1) / 2), obj_id=distractor.obj_id)
    status = _act(world, t, action)
    assert not status.success and status.failure


def test_sweep_past_the_line_fails(world):
    t = _start(world, "sweep_without_exceeding", 2)
    block = t.swept[0]
    start = world.xy(block)
    lx0, lx1, _, _ = t.line_box
    action = Action(tuple(start), ((lx0 + lx1) / 2, float(np.clip(start[1], -0.1, 0.1))), obj_id=block)
    status = _act(world, t, action)
    assert status.failure and "line" in status.failure


def test_client_keeps_its_bound_functions_and_still_closes():
    """World's PyBullet client binds each function once (the library builds a partial on every call); disconnect
    is not kept, since looking it up is what marks the client closed."""
    import pybullet as p

    from vimagen.sim.world import World

    w = World()
    bc = w.bc
    assert bc.getNumBodies is bc.getNumBodies and bc.getNumBodies() >= 2
    client = bc._client
    w.close()
    assert bc._client == -1 and "disconnect" not in bc.__dict__
    assert not p.isConnected(physicsClientId=client)
