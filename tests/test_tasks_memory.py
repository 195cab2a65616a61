"""follow_motion, manipulate_old_neighbor, pick_in_order_then_restore, sweep_without_touching: the oracle
solves them, plausible wrong actions fail, prompts follow the templates, objects come from the pools."""
import itertools
import math
import re

import numpy as np
import pytest

from vimagen.records import Action
from vimagen.sim import effectors
from vimagen.sim.cameras import TOP
from vimagen.sim.episode import make_task, run_episode
from vimagen.sim.partitions import pools
from vimagen.sim.tasks import TASKS
from vimagen.sim.tasks.follow_motion import CENTRE, POINTS, RADIUS
from vimagen.sim.tasks.manipulate_old_neighbor import DIRECTIONS, ROWS_X

PARTITION = {"follow_motion": "L4", "sweep_without_touching": "L4", "manipulate_old_neighbor": "train",
             "pick_in_order_then_restore": "train"}
TEXT_PLACEHOLDERS = {"manipulate_old_neighbor": "direction", "sweep_without_touching": "det"}


def _start(world, task, seed, partition=None):
    t = make_task(world, task, partition or PARTITION[task], seed)
    prompt, assets = t.reset()
    world.settle()
    t.evaluate()  # as run_episode does before the first action
    return t, prompt, assets


def _act(world, t, action):
    moved = effectors.execute(world, action, t.end_effector)
    t.after_action(action, moved)
    return t.evaluate()


@pytest.mark.parametrize("task,partition", [*PARTITION.items(), ("manipulate_old_neighbor", "L3"),
                                            ("pick_in_order_then_restore", "L2")])
def test_oracle_solves(world, task, partition):
    episodes = [run_episode(world, task, partition, seed) for seed in range(3)]
    assert all(e.success for e in episodes), [(e.seed, e.failure) for e in episodes if not e.success]
    assert all(len(e.actions) <= TASKS[task].max_steps for e in episodes)


@pytest.mark.parametrize("task", sorted(PARTITION))
def test_prompt_matches_template(world, task):
    t, prompt, assets = _start(world, task, 4)
    template = TASKS[task].template
    word = TEXT_PLACEHOLDERS.get(task)
    expected = template.replace("{" + word + "}", t.info[word]) if word else template
    assert prompt == expected
    image_names = set(re.findall(r"\{(\w+)\}", template)) - {word}
    assert {a.name for a in assets} == image_names
    kinds = {a.name: a.type for a in assets}
    if task == "follow_motion":
        assert kinds == {"dragged_obj": "object", "frame_0": "scene", "frame_1": "scene", "frame_2": "scene"}
    else:
        assert set(kinds.values()) == {"object"}


POOL_CASES = [("follow_motion", "L4"), ("sweep_without_touching", "L4"), ("manipulate_old_neighbor", "L2"),
              ("manipulate_old_neighbor", "L3"), ("pick_in_order_then_restore", "L2"),
              ("pick_in_order_then_restore", "L3")]


@pytest.mark.parametrize("task,partition", POOL_CASES)
def test_objects_come_from_the_partition_pools(world, task, partition):
    p = pools(partition)
    for seed in range(3):
        _start(world, task, seed, partition)
        for o in world.objects:
            if task == "sweep_without_touching":
                if o.shape == "small block":
                    assert o.texture in p.dragged_textures
                else:
                    assert o.shape in ("three-sided rectangle", "line") and o.texture in p.base_textures
            elif o.role == "base":
                assert o.shape in p.base_shapes and o.texture in p.base_textures
            else:
                assert o.shape in p.dragged_shapes
                # follow_motion draws from all of VIMA's textures: the partition's dragged and base ones.
                textures = p.dragged_textures
                if task == "follow_motion":
                    textures += p.base_textures
                assert o.texture in textures


def test_same_seed_same_scene(world):
    for task in sorted(PARTITION):
        scenes = []
        for _ in range(2):
            t, prompt, _ = _start(world, task, 11)
            scenes.append((prompt, t.info, [(o.description, o.pose_before) for o in world.objects]))
        assert scenes[0] == scenes[1]


# ------------------------------------------------------------------------------------------ follow_motion
def test_follow_motion_points_and_frames(world):
    t, _, assets = _start(world, "follow_motion", 2)
    path = t.info["motion_points"]
    assert all((b - a) % len(POINTS) in (1, len(POINTS) - 1) for a, b in itertools.pairwise(path))
    dragged = next(o for o in world.objects if o.role == "dragged")
    distractor = next(o for o in world.objects if o.role == "distractor")
    assert np.allclose(world.xy(dragged.obj_id), POINTS[path[0]], atol=0.01)
    assert np.allclose(world.xy(distractor.obj_id), CENTRE, atol=0.01)
    assert all(math.isclose(math.dist(xy, CENTRE), RADIUS) for xy in POINTS)
    assert (dragged.shape, dragged.texture) != (distractor.shape, distractor.texture)
    frames = [a for a in assets if a.type == "scene"]
    for frame, k in zip(frames, path):
        shown, centre = frame.objects  # the dragged object and the frame's own centre object (as in VIMA)
        assert shown.obj_id == dragged.obj_id and centre.role == "scene distractor"
        assert (centre.shape, centre.texture) != (dragged.shape, dragged.texture)
        rows, cols = np.nonzero(frame.image.segm_top == dragged.obj_id)
        col, row = TOP.pixel(*POINTS[k])
        assert abs(col - cols.mean()) < 6 and abs(row - rows.mean()) < 6  # the object stands at point k
    assert [o.obj_id for o in world.objects] == [dragged.obj_id, distractor.obj_id]  # frame objects are gone


@pytest.mark.parametrize("seed", [0, 1])
def test_follow_motion_wrong_point_fails(world, seed):
    t, _, _ = _start(world, "follow_motion", seed)
    path = t.info["motion_points"]
    dragged = t.stages[0][0].obj_id
    wrong = next(k for k in range(len(POINTS)) if k not in (path[0], path[1]))
    status = _act(world, t, t.place_action(dragged, POINTS[wrong]))
    assert status.failure and "move 1" in status.failure


def test_follow_motion_second_move_must_follow(world):
    t, _, _ = _start(world, "follow_motion", 3)
    path = t.info["motion_points"]
    dragged = t.stages[0][0].obj_id
    assert _act(world, t, t.oracle()).failure is None
    wrong = next(k for k in range(len(POINTS)) if k not in (path[1], path[2]))
    status = _act(world, t, t.place_action(dragged, POINTS[wrong]))
    assert not status.success and status.failure and "move 2" in status.failure


# -------------------------------------------------------------------------------- manipulate_old_neighbor
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_old_neighbor_lies_in_the_direction(world, seed):
    t, _, _ = _start(world, "manipulate_old_neighbor", seed)
    first, second = (t.stages[k][0].obj_id for k in (0, 1))
    dr, dc = DIRECTIONS[t.info["direction"]]
    step = np.array([dr * (ROWS_X[1] - ROWS_X[0]), dc * 0.25])
    start = {o.obj_id: np.asarray(o.pose_before.position[:2]) for o in world.objects}
    assert np.allclose(start[second] - start[first], step, atol=0.04)
    assert sum(o.role == "distractor" for o in world.objects) == 3


@pytest.mark.parametrize("seed", [0, 1])
def test_old_neighbor_first_fails(world, seed):
    t, _, _ = _start(world, "manipulate_old_neighbor", seed)
    neighbour = t.stages[1][0]
    status = _act(world, t, t.place_action(neighbour.obj_id, t._target_xy(neighbour)))
    assert status.failure and "first" in status.failure


def test_old_neighbor_distractor_into_base_fails(world):
    t, _, _ = _start(world, "manipulate_old_neighbor", 3)
    assert _act(world, t, t.oracle()).failure is None
    distractor = next(o for o in world.objects if o.role == "distractor")
    status = _act(world, t, t.place_action(distractor.obj_id, t._target_xy(t.stages[1][0])))
    assert status.failure and "distractor" in status.failure


def test_old_neighbor_onto_a_distractor_fails(world):
    t, _, _ = _start(world, "manipulate_old_neighbor", 4)
    target = t.stages[0][0].obj_id
    distractor = next(o for o in world.objects if o.role == "distractor")
    status = _act(world, t, t.place_action(target, world.xy(distractor.obj_id)))
    assert status.failure and "onto the distractor" in status.failure


# ----------------------------------------------------------------------------- pick_in_order_then_restore
def _order_goals(t):
    return [stage[0] for stage in t.stages]  # base 1, base 2, original base


def test_pick_in_order_starts_in_its_own_base(world):
    for seed in range(3):
        t, _, _ = _start(world, "pick_in_order_then_restore", seed)
        first, _, home = _order_goals(t)
        assert t.goal_reached(home) and not t.goal_reached(first) and t.stage == 0
        bases = [o for o in world.objects if o.role == "base"]
        assert len(bases) == 6 and len({o.shape for o in bases}) == 1 and len({o.texture for o in bases}) == 6


def test_pick_in_order_second_base_first_fails(world):
    t, _, _ = _start(world, "pick_in_order_then_restore", 0)
    _, second, _ = _order_goals(t)
    status = _act(world, t, t.place_action(second.obj_id, t._target_xy(second)))
    assert status.failure and "order" in status.failure


def test_pick_in_order_restore_before_second_base_fails(world):
    t, _, _ = _start(world, "pick_in_order_then_restore", 1)
    _, _, home = _order_goals(t)
    assert _act(world, t, t.oracle()).failure is None
    status = _act(world, t, t.place_action(home.obj_id, t._target_xy(home)))
    assert status.failure and "order" in status.failure


@pytest.mark.parametrize("seed", [2, 3])
def test_pick_in_order_restore_into_wrong_base_fails(world, seed):
    def restore_elsewhere(state):
        t = state.task
        if len(state.actions) < 2:
            return t.oracle()
        home = _order_goals(t)[2]
        assert t.stage == 2  # bases 1 and 2 done
        w = t.world
        wrong = [o for o in w.objects if o.role == "base" and o.obj_id != home.target_obj]
        return t.place_action(home.obj_id, w.xy(wrong[len(state.actions) % len(wrong)].obj_id))

    episode = run_episode(world, "pick_in_order_then_restore", "train", seed, policy=restore_elsewhere)
    assert not episode.success and episode.failure == "step budget spent"
    assert len(episode.actions) == TASKS["pick_in_order_then_restore"].max_steps


# --------------------------------------------------------------------------------- sweep_without_touching
@pytest.mark.parametrize("seed", [0, 1])
def test_sweep_across_the_line_fails(world, seed):
    t, _, _ = _start(world, "sweep_without_touching", seed)
    block = t.swept[0]
    x0, x1, _, _ = t.zone
    status = _act(world, t, Action(tuple(world.xy(block)), ((x0 + x1) / 2, 0.0), obj_id=block))
    # The block passed over the line and came to rest past it: only the check along its path catches that.
    assert not t._inside(t._corners(block), t.line_box).any()
    assert status.failure and "line" in status.failure


def test_sweep_around_the_line_keeps_going(world):
    t, _, _ = _start(world, "sweep_without_touching", 0)
    first = t.oracle()
    _, _, _, ly1 = t.line_box
    assert abs(first.pose1_position[1]) > ly1  # out to a side lane, never toward the line
    status = _act(world, t, first)
    assert status.failure is None


def test_sweep_distractor_into_zone_fails(world):
    t, _, _ = _start(world, "sweep_without_touching", 5)
    distractor = t.distractors[0].obj_id
    start = world.xy(distractor)
    side = 1.0 if start[1] >= 0 else -1.0
    # Around the line through the side lane, then in: the route is right, the block is not.
    for end in ((0.62, side * 0.19), (0.37, side * 0.19), (0.37, 0.0)):
        status = _act(world, t, Action(tuple(world.xy(distractor)), end, obj_id=distractor))
    assert status.failure and "distractor" in status.failure
