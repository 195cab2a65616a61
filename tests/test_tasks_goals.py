"""scene_understanding, rearrange, rearrange_then_restore, same_shape, same_texture: oracle, wrong moves, prompts,
pools."""
import numpy as np
import pytest

from vimagen.recorder import episode_row
from vimagen.sim import effectors
from vimagen.sim.episode import make_task, run_episode
from vimagen.sim.partitions import PARTITION_TASKS, pools
from vimagen.sim.shapes import SHAPES
from vimagen.sim.tasks import TASKS
from vimagen.sim.textures import TEXTURES

GOAL_TASKS = ("scene_understanding", "rearrange", "rearrange_then_restore", "same_shape", "same_texture")
TASK_PARTITIONS = [(t, p) for t in GOAL_TASKS for p in ("train", "L1", "L2", "L3", "L4") if t in PARTITION_TASKS[p]]


def _home(task):
    return "train" if task in PARTITION_TASKS["train"] else "L4"


def _start(world, task, seed, partition=None):
    t = make_task(world, task, partition or _home(task), seed)
    prompt, assets = t.reset()
    world.settle()
    assert not t.evaluate().done
    return t, prompt, assets


def _act(world, t, action):
    moved = effectors.execute(world, action, t.end_effector)
    t.after_action(action, moved)
    return t.evaluate()


def _seed_where(world, task, condition, limit=60):
    for seed in range(limit):
        t, _, _ = _start(world, task, seed)
        if condition(t):
            return t
    pytest.fail(f"no seed below {limit} gives the wanted {task} scene")


def _role(world, role):
    return [o for o in world.objects if o.role == role]


@pytest.mark.parametrize("task", GOAL_TASKS)
def test_oracle_solves(world, task):
    results = [run_episode(world, task, _home(task), s) for s in (10, 11, 12)]
    assert all(e.success for e in results), [(e.seed, e.failure) for e in results]
    for e in results:
        assert len(e.actions) <= TASKS[task].max_steps


@pytest.mark.parametrize("task", ("scene_understanding", "rearrange_then_restore"))
def test_same_seed_same_bytes(world, task):
    first = episode_row(run_episode(world, task, "train", 5), {})
    run_episode(world, "same_shape", "train", 1)
    assert episode_row(run_episode(world, task, "train", 5), {}) == first


# ---------------------------------------------------------------- prompts


def test_scene_understanding_prompt(world):
    t, prompt, assets = _start(world, "scene_understanding", 0)
    dragged, base = _role(world, "dragged")[0], _role(world, "base")[0]
    assert prompt == f"Put the {dragged.texture} object in {{scene}} into the {base.texture} object."
    assert dragged.texture != base.texture
    (scene,) = assets
    assert scene.name == "scene" and scene.type == "scene"
    # The scene holds the dragged object (same look) and one scene distractor of another texture, not the base.
    assert [o.obj_id for o in scene.objects][0] == dragged.obj_id
    extra = scene.objects[1]
    assert extra.texture != dragged.texture and extra.obj_id not in world.bodies
    ids = set(np.unique(scene.image.segm_top))
    assert dragged.obj_id in ids and extra.obj_id in ids and base.obj_id not in ids


@pytest.mark.parametrize("task, template", [
    ("rearrange", "Rearrange to this {scene}."),
    ("rearrange_then_restore", "Rearrange objects to this setup {scene} and then restore."),
])
def test_rearrange_prompt_shows_targets(world, task, template):
    t, prompt, assets = _start(world, task, 1)
    assert prompt == template
    (scene,) = assets
    assert scene.type == "scene"
    dragged = _role(world, "dragged")
    assert [o.obj_id for o in scene.objects] == [d.obj_id for d in dragged]
    ids = set(np.unique(scene.image.segm_top))
    assert {d.obj_id for d in dragged} <= ids
    assert not {d.obj_id for d in _role(world, "distractor")} & ids  # the distractor is not pictured
    # The goals are the pictured (target) poses, away from where the objects start.
    for goal in t.stages[0]:
        assert np.linalg.norm(world.xy(goal.obj_id) - np.asarray(goal.target)) > goal.tolerance


@pytest.mark.parametrize("task, template", [
    ("same_shape", "Put all objects with the same profile as {base_obj} into it."),
    ("same_texture", "Put all objects with the same texture as {base_obj} into it."),
])
def test_fill_base_prompt(world, task, template):
    t, prompt, assets = _start(world, task, 2)
    assert prompt == template
    (asset,) = assets
    base = _role(world, "base")[0]
    assert asset.name == "base_obj" and asset.type == "object" and asset.objects[0].obj_id == base.obj_id


# ---------------------------------------------------------------- pools


def _fill_shapes(p):
    return set(p.dragged_shapes) - {"block"} | {"shorter block"}


@pytest.mark.parametrize("task, partition", TASK_PARTITIONS)
def test_objects_come_from_partition_pools(world, task, partition):
    p = pools(partition)
    for seed in range(3):
        t, _, assets = _start(world, task, seed, partition)
        base = _role(world, "base")
        dragged = _role(world, "dragged")
        distractors = _role(world, "distractor")
        if task == "scene_understanding":
            (b,), (d,), (x,) = base, dragged, distractors
            assert b.shape in p.base_shapes and b.texture in p.base_textures
            assert d.shape in p.dragged_shapes and d.texture in p.dragged_textures
            if x.shape in p.base_shapes:  # a second base, in another texture
                assert x.shape == b.shape and x.texture != b.texture
                assert x.texture in p.dragged_textures + p.base_textures
            else:  # another shape in the dragged texture
                assert x.shape in p.dragged_shapes and x.shape != d.shape and x.texture == d.texture
            extra = assets[0].objects[1]
            assert extra.shape in p.dragged_shapes + p.base_shapes
            assert extra.texture in p.dragged_textures + p.base_textures
        elif task in ("rearrange", "rearrange_then_restore"):
            assert not base and 1 <= len(dragged) <= 3
            allowed = TEXTURES if partition == "L3" else p.dragged_textures  # VIMA's L3 keeps all 49
            assert all(d.shape in p.dragged_shapes and d.texture in allowed for d in dragged)
            assert len(distractors) == (len(dragged) == 1)
            for x in distractors:
                assert x.shape in p.dragged_shapes and x.shape not in {d.shape for d in dragged}
                assert x.texture in TEXTURES
        else:
            (b,), (x,) = base, distractors
            assert len(dragged) == 2
            assert b.shape in p.base_shapes and b.texture in p.base_textures
            shapes = _fill_shapes(p)
            assert all(o.shape in shapes for o in dragged + distractors)
            assert x.texture in p.dragged_textures and x.texture not in {d.texture for d in dragged}
            profile = SHAPES[b.shape].profile
            if task == "same_shape":
                assert all(SHAPES[d.shape].profile == profile and d.texture in p.dragged_textures for d in dragged)
                assert SHAPES[x.shape].profile != profile
            else:
                assert all(d.texture == b.texture for d in dragged)


# ---------------------------------------------------------------- wrong moves


def test_scene_understanding_distractor_into_base_fails(world):
    t = _seed_where(world, "scene_understanding", lambda t: t.info["distractor"] == "dragged")
    status = _act(world, t, t.place_action(t.distractor.obj_id, world.xy(t.base.obj_id)))
    assert status.failure and "distractor" in status.failure


def test_scene_understanding_wrong_base_fails(world):
    t = _seed_where(world, "scene_understanding", lambda t: t.info["distractor"] == "base")
    status = _act(world, t, t.place_action(t.dragged.obj_id, world.xy(t.distractor.obj_id)))
    assert status.failure and "distractor" in status.failure


def _oracle_stage(world, t):
    """Let the oracle act until the current stage is complete."""
    stage, status = t.stage, None
    while t.stage == stage:
        status = _act(world, t, t.oracle())
        assert not status.failure, status.failure
    return status


def test_rearrange_conflicting_distractor_left_on_target_fails(world):
    t = _seed_where(world, "rearrange", lambda t: t.arrangement.away is not None)
    goal = t.stages[0][0]
    status = _act(world, t, t.place_action(goal.obj_id, goal.target))  # dropped onto the distractor
    assert status.failure and "distractor" in status.failure


def test_rearrange_moving_the_distractor_instead_fails(world):
    t = _seed_where(world, "rearrange", lambda t: t.arrangement.distractor is not None
                    and t.arrangement.away is None)
    goal = t.stages[0][0]
    status = _act(world, t, t.place_action(t.arrangement.distractor.obj_id, goal.target))
    assert not status.success
    status = _act(world, t, t.place_action(goal.obj_id, goal.target))
    assert status.failure and "distractor" in status.failure


def test_rearrange_then_restore_needs_both_stages(world):
    t = _seed_where(world, "rearrange_then_restore", lambda t: len(t.stages[0]) >= 2)
    # At the start every object already sits at its restore goal: that counts for nothing before the rearrange.
    assert all(t.goal_reached(g) for g in t.stages[1])
    status = _oracle_stage(world, t)
    assert t.stage == 1 and not status.success  # rearranged, restore skipped: not a success
    status = _oracle_stage(world, t)
    assert status.success


def test_rearrange_then_restore_restore_skipped_is_not_success(world):
    e = run_episode(world, "rearrange_then_restore", "train", 4,
                    policy=lambda s: s.task.oracle() if s.task.stage == 0 else None)
    assert not e.success and e.failure == "policy stopped"


@pytest.mark.parametrize("task", ("same_shape", "same_texture"))
def test_non_matching_object_into_base_fails(world, task):
    t, _, _ = _start(world, task, 3)
    status = _act(world, t, t.place_action(t.distractor.obj_id, world.xy(t.base.obj_id)))
    assert status.failure and "distractor" in status.failure


@pytest.mark.parametrize("task", ("same_shape", "same_texture"))
def test_one_match_in_base_is_not_success(world, task):
    t, _, _ = _start(world, task, 4)
    status = _act(world, t, t.oracle())
    assert not status.done
    # The second target put onto the distractor instead of the base fails.
    second = t.targets[1]
    status = _act(world, t, t.place_action(second.obj_id, world.xy(t.distractor.obj_id)))
    assert status.failure and "distractor" in status.failure
