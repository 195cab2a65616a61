"""novel_adj, novel_noun, novel_adj_and_noun, twist: oracle, wrong actions, prompts, pools."""
import math

import numpy as np
import pytest

from vimagen.recorder import episode_row
from vimagen.sim import effectors
from vimagen.sim.episode import make_task, run_episode
from vimagen.sim.partitions import DEFAULT_SEED, TEXTURE_SET_1, TEXTURE_SET_2, pools
from vimagen.sim.shapes import NO_SYMMETRY, SHAPES
from vimagen.sim.tasks._novel import (
    NEUTRAL_TEXTURE,
    NOVEL_ADJECTIVES,
    NOVEL_NOUNS,
    SHORT_RATIO,
    TALL_EXTRA,
    adjective_pools,
)
from vimagen.sim.tasks.novel_adj import INSTRUCTION, SUPPORTS
from vimagen.sim.tasks.twist import ANGLES
from vimagen.sim.textures import TEXTURES, dark_name, is_dark, light_name

RUNS = [("novel_adj", p) for p in ("train", "L1", "L2", "L3")] + \
       [("novel_noun", p) for p in ("train", "L2", "L3")] + \
       [("twist", p) for p in ("train", "L2", "L3")] + [("novel_adj_and_noun", "L4")]
SEEDS = (0, 1, 2)


def _start(world, task, partition="train", seed=0):
    t = make_task(world, task, partition, seed)
    prompt, assets = t.reset()
    world.settle()
    return t, prompt, assets


def _act(world, t, action):
    moved = effectors.execute(world, action, t.end_effector)
    t.after_action(action, moved)
    return t.evaluate()


def _role(world, role):
    return [o for o in world.objects if o.role == role]


@pytest.mark.parametrize("task,partition", RUNS)
def test_oracle_solves(world, task, partition):
    episodes = [run_episode(world, task, partition, DEFAULT_SEED[partition] + s) for s in SEEDS]
    assert all(e.success for e in episodes), [(e.seed, e.failure) for e in episodes if not e.success]


@pytest.mark.parametrize("task", ["novel_adj", "twist"])
def test_same_seed_same_bytes(world, task):
    from vimagen.sim.world import World

    first = episode_row(run_episode(world, task, "train", 5), {})
    run_episode(world, task, "train", 6)  # another episode in between must not matter
    again = episode_row(run_episode(world, task, "train", 5), {})
    fresh_world = World()
    try:
        fresh = episode_row(run_episode(fresh_world, task, "train", 5), {})
    finally:
        fresh_world.close()
    assert first == again == fresh


# ------------------------------------------------------------------ novel_adj / novel_adj_and_noun
@pytest.mark.parametrize("task,partition", [("novel_adj", "train"), ("novel_adj_and_noun", "L4")])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moving_the_look_alike_fails(world, task, partition, seed):
    t, _, _ = _start(world, task, partition, seed)
    base = _role(world, "base")[0]
    confusion = next(o for o in _role(world, "distractor") if o.shape == _role(world, "dragged")[0].shape)
    status = _act(world, t, t.place_action(confusion.obj_id, world.xy(base.obj_id)))
    assert not status.success and status.failure and "distractor" in status.failure


def test_dragged_onto_the_look_alike_fails(world):
    t, _, _ = _start(world, "novel_adj", "train", 3)
    dragged = _role(world, "dragged")[0]
    confusion = _role(world, "distractor")[0]
    status = _act(world, t, t.place_action(dragged.obj_id, world.xy(confusion.obj_id)))
    assert not status.success and status.failure


@pytest.mark.parametrize("seed", range(8))
def test_adjective_picks_the_right_object(world, seed):
    t, _, assets = _start(world, "novel_adj", "train", seed)
    dragged, = _role(world, "dragged")
    confusion, = _role(world, "distractor")
    meaning, less = t.info["adjective"], t.info["adv"] == "less "
    holder, other = (confusion, dragged) if less else (dragged, confusion)
    assert dragged.shape == confusion.shape
    if meaning in ("shorter", "taller"):
        assert holder.texture == other.texture
        short, tall = (holder, other) if meaning == "shorter" else (other, holder)
        nominal = SHAPES[dragged.shape].size[2]
        assert SHORT_RATIO[0] <= short.size[2] / nominal <= SHORT_RATIO[1]
        assert tall.size[2] / nominal == pytest.approx(short.size[2] / nominal + TALL_EXTRA)
    else:
        assert holder.size == other.size
        light, dark = (holder, other) if meaning == "lighter color" else (other, holder)
        assert not is_dark(light.texture) and dark.texture == dark_name(light.texture)
    # Every demo pair shows the same meaning: the first of a pair has the adjective.
    by_name = {a.name: a.objects[0] for a in assets}
    for i in (1, 2, 3):
        a, b = by_name[f"demo_blicker_obj_{i}"], by_name[f"demo_less_blicker_obj_{i}"]
        assert a.shape == b.shape
        if meaning == "taller":
            assert a.size[2] > b.size[2] and a.texture == b.texture
        elif meaning == "shorter":
            assert a.size[2] < b.size[2] and a.texture == b.texture
        elif meaning == "lighter color":
            assert b.texture == dark_name(a.texture) and a.size == b.size
        else:
            assert a.texture == dark_name(b.texture) and a.size == b.size


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_novel_adj_prompt_matches_template(world, seed):
    t, prompt, assets = _start(world, "novel_adj", "train", seed)
    assert t.info["novel_adj"] in NOVEL_ADJECTIVES and t.info["adv"] in ("", "less ")
    assert prompt == (SUPPORTS + INSTRUCTION).replace("{adv}", t.info["adv"]).replace("{novel_adj}",
                                                                                   t.info["novel_adj"])
    assert prompt.startswith("{demo_blicker_obj_1} is ")
    names = {f"demo_blicker_obj_{i}" for i in (1, 2, 3)} | {f"demo_less_blicker_obj_{i}" for i in (1, 2, 3)}
    assert {a.name for a in assets} == names | {"dragged_obj", "base_obj"}
    assert all(a.type == "object" for a in assets)
    by_name = {a.name: a for a in assets}
    dragged = _role(world, "dragged")[0]
    shown = by_name["dragged_obj"].objects[0]
    assert shown.texture == NEUTRAL_TEXTURE and shown.shape == dragged.shape
    assert shown.size == pytest.approx(SHAPES[dragged.shape].size)  # normal height whatever the workspace one
    assert by_name["base_obj"].objects[0].texture == NEUTRAL_TEXTURE
    # Neutral grey on white: the object's pixels are grey (R >= G >= B, nearly equal), the rest white.
    image = by_name["dragged_obj"].image
    mask = image.segm_top == shown.obj_id
    assert mask.sum() > 50
    rgb = image.rgb_top[mask].astype(int)
    assert (np.abs(rgb[:, 0] - rgb[:, 2]) < 30).all() and (image.rgb_top[~mask] == 255).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_novel_adj_and_noun_prompt_matches_template(world, seed):
    t, prompt, assets = _start(world, "novel_adj_and_noun", "L4", seed)
    n1, n2 = t.info["novel_name_dragged_obj"], t.info["novel_name_base_obj"]
    assert n1 != n2 and {n1, n2} <= set(NOVEL_NOUNS)
    defs = [f"This is a {n1} {{dragged_obj}}.", f"This is a {n2} {{base_obj}}."]
    rest = (SUPPORTS + INSTRUCTION).replace("{dragged_obj}", n1).replace("{base_obj}", n2)
    rest = rest.replace("{adv}", t.info["adv"]).replace("{novel_adj}", t.info["novel_adj"])
    assert prompt in (f"{defs[0]} {defs[1]} {rest}", f"{defs[1]} {defs[0]} {rest}")
    assert prompt.endswith(f"Put the {t.info['adv']}{t.info['novel_adj']} {n1} into the {n2}.")
    assert {a.name for a in assets} >= {"dragged_obj", "base_obj", "demo_blicker_obj_3"}
    # Base, dragged, look-alike and two geometric distractors.
    assert len(world.objects) == 5 and len(_role(world, "distractor")) == 3


@pytest.mark.parametrize("partition", ["train", "L1", "L2", "L3"])
def test_novel_adj_draws_from_partition_pools(world, partition):
    p = pools(partition)
    light = {"train": TEXTURE_SET_1, "L1": TEXTURE_SET_1, "L2": TEXTURE_SET_2, "L3": TEXTURES}[partition]
    ap = adjective_pools(p)
    assert "block" not in ap.dragged_shapes and set(ap.dragged_shapes) <= set(p.dragged_shapes)
    assert len(ap.dragged_textures) == {"train": 24, "L1": 24, "L2": 28, "L3": 66}[partition]
    for seed in range(3):
        _, _, assets = _start(world, "novel_adj", partition, DEFAULT_SEED[partition] + seed)
        shown = [a.objects[0] for a in assets if a.name.startswith("demo")]
        for o in world.objects + shown:
            if o.role == "base":
                assert o.shape in p.base_shapes and o.texture in p.base_textures
            else:
                assert o.shape in ap.dragged_shapes and o.texture in ap.dragged_textures
                assert light_name(o.texture) in light


def test_novel_adj_and_noun_draws_from_partition_pools(world):
    p = pools("L4")
    ap = adjective_pools(p)
    assert len(ap.dragged_shapes) == 18 and len(ap.base_shapes) == 6 and len(ap.dragged_textures) == 66
    for seed in range(3):
        _start(world, "novel_adj_and_noun", "L4", DEFAULT_SEED["L4"] + seed)
        dragged = _role(world, "dragged")[0]
        base = _role(world, "base")[0]
        assert base.shape in p.base_shapes and base.texture in p.base_textures
        assert dragged.shape in ap.dragged_shapes and dragged.texture in ap.dragged_textures
        geometric = [o for o in _role(world, "distractor") if o.shape != dragged.shape]
        assert len(geometric) == 2
        for o in geometric:
            assert o.shape in ap.dragged_shapes + ap.base_shapes and o.shape != base.shape
            assert o.texture in ap.dragged_textures + ap.base_textures
            assert world.is_movable(o.obj_id) == (o.shape in ap.dragged_shapes)


# ------------------------------------------------------------------ novel_noun
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_novel_noun_prompt_matches_template(world, seed):
    t, prompt, assets = _start(world, "novel_noun", "train", seed)
    n1, n2 = t.info["novel_name_dragged_obj"], t.info["novel_name_base_obj"]
    assert n1 != n2 and {n1, n2} <= set(NOVEL_NOUNS)
    d1, d2 = f"This is a {n1} {{dragged_obj_1}}.", f"This is a {n2} {{base_obj}}."
    assert prompt in (f"{d1} {d2} Put a {n1} into a {n2}.", f"{d2} {d1} Put a {n1} into a {n2}.")
    assert [a.name for a in assets] == ["dragged_obj_1", "base_obj"]
    assert all(a.type == "object" and a.objects[0].texture == NEUTRAL_TEXTURE for a in assets)


def test_novel_noun_definition_order_varies(world):
    starts = {_start(world, "novel_noun", "train", s)[1].split(" ")[4] for s in range(12)}
    assert starts == {"{dragged_obj_1}.", "{base_obj}."}


@pytest.mark.parametrize("seed", [0, 1])
def test_novel_noun_wrong_object_fails(world, seed):
    t, _, _ = _start(world, "novel_noun", "train", seed)
    base, distractor = _role(world, "base")[0], _role(world, "distractor")[0]
    if world.is_movable(distractor.obj_id):
        status = _act(world, t, t.place_action(distractor.obj_id, world.xy(base.obj_id)))
    else:  # a base-shaped distractor cannot be moved: put the dragged object into it instead
        dragged = _role(world, "dragged")[0]
        status = _act(world, t, t.place_action(dragged.obj_id, world.xy(distractor.obj_id)))
    assert not status.success and status.failure


@pytest.mark.parametrize("partition", ["train", "L2", "L3"])
def test_novel_noun_draws_from_partition_pools(world, partition):
    p = pools(partition)
    for seed in range(4):
        _start(world, "novel_noun", partition, DEFAULT_SEED[partition] + seed)
        (base,), (dragged,), (distractor,) = (_role(world, r) for r in ("base", "dragged", "distractor"))
        assert base.shape in p.base_shapes and base.texture in p.base_textures
        assert dragged.shape in p.dragged_shapes and dragged.texture in p.dragged_textures
        assert distractor.shape in p.dragged_shapes + p.base_shapes
        assert distractor.shape not in (base.shape, dragged.shape)
        assert distractor.texture in p.dragged_textures + p.base_textures


# ------------------------------------------------------------------ twist
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_twist_wrong_angle_fails(world, seed):
    t, _, _ = _start(world, "twist", "train", seed)
    angle = math.radians(t.info["angle_in_degree"])
    goals = t.stages[0]
    for g in goals:
        yaw = world.pose(g.obj_id).yaw
        # Counter-clockwise instead of clockwise (for 180 degrees both are the same: be 30 degrees short).
        wrong = yaw + angle if t.info["angle_in_degree"] != 180 else yaw - angle + math.radians(30)
        status = _act(world, t, t.place_action(g.obj_id, g.target, wrong))
        assert not status.success
    for k, g in enumerate(goals):
        status = _act(world, t, t.place_action(g.obj_id, g.target, g.yaw))
        assert status.success == (k == len(goals) - 1), status  # every target must be twisted


def test_twist_rotating_a_distractor_does_not_succeed(world):
    t, _, _ = _start(world, "twist", "train", 0)
    distractor = _role(world, "distractor")[0]
    angle = math.radians(t.info["angle_in_degree"])
    status = _act(world, t, t.place_action(distractor.obj_id, world.xy(distractor.obj_id),
                                           world.pose(distractor.obj_id).yaw - angle))
    assert not status.success


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_twist_prompt_matches_template(world, seed):
    t, prompt, assets = _start(world, "twist", "train", seed)
    targets = _role(world, "dragged")
    texture = targets[0].texture
    assert prompt == ('"Twist" is defined as rotating object a specific angle. For examples: '
                      'From {before_twist_1} to {after_twist_1}. From {before_twist_2} to {after_twist_2}. '
                      f'From {{before_twist_3}} to {{after_twist_3}}. Now twist all {texture} objects.')
    assert t.info["angle_in_degree"] in ANGLES and ANGLES == tuple(range(30, 151, 30))
    assert 1 <= len(targets) <= 2 and len(world.objects) == 3
    assert [a.name for a in assets] == [f"{w}_twist_{i}" for i in (1, 2, 3) for w in ("before", "after")]
    assert all(a.type == "scene" for a in assets)
    for before, after in zip(assets[::2], assets[1::2]):
        demo, = before.objects
        assert after.objects == [demo] and demo.texture != texture
        assert demo.shape in {o.shape for o in targets}
        assert 0.4375 <= demo.pose_before.position[0] <= 0.5625 and abs(demo.pose_before.position[1]) <= 0.375
        # Only the example object is in the picture, and it is turned between the two.
        for a in (before, after):
            assert set(np.unique(a.image.segm_top)) <= {0, 1, 255, demo.obj_id}
        assert (before.image.segm_top != after.image.segm_top).any()
    assert all(g.tolerance == 0.05 for g in t.stages[0])
    assert demo.obj_id not in world.bodies  # the examples leave the workspace empty of them


@pytest.mark.parametrize("partition", ["train", "L1", "L2", "L3"])
def test_twist_draws_from_partition_pools(world, partition):
    p = pools(partition)
    textures = TEXTURES if partition == "L3" else p.dragged_textures
    for seed in range(4):
        _, _, assets = _start(world, "twist", partition, DEFAULT_SEED[partition] + seed)
        targets = _role(world, "dragged")
        for o in world.objects + [a.objects[0] for a in assets]:
            assert o.shape in p.dragged_shapes and SHAPES[o.shape].symmetry == NO_SYMMETRY
            assert o.texture in textures
        if partition == "L3":
            assert {o.shape for o in world.objects} == {"letter R"}
        assert len({o.texture for o in targets}) == 1
        assert all(o.texture != targets[0].texture for o in _role(world, "distractor"))
