"""LLaRA's auxiliary sets, built from the same episodes and the same oracle detections.

- obj_det: every object of an image (each observation and each prompt asset) with its box.
- obj_loc: where one named object is (one sample per object and image).
- act_pred: the action that turns observation t-1 into observation t (given as detection text).
- fut_pred: the scene after an action (detection text of observation t), given observation t-1 and the action.
- spa_rel: left/right, top/bottom and centre distances of every ordered pair of objects of an image.
- tmp_rel: how the centre distance of every ordered pair changes between observations t-1 and t.
Aux-B = the first four, Aux-D = all six. Questions are drawn from LLaRA's template lists with a generator
seeded by (seed, set, episode), so a conversion is the same on every run and with any number of workers.

scene_loc (format scene-loc) is vimagen's own, not LLaRA's: where one named object is, read from text alone. The
human turn is the detection text of the observations so far as a litevlp-m request writes it ("Observation before
step k: ..." for every earlier one, where a request shows the last --max-history, then "Current observation: ..."),
with no image; the answer is the object's box in the current observation. A litevlp-m request lists every current
object with its box, so a policy that names the right object has only to copy that box; this set teaches the copy.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Iterator

import numpy as np

from detectors import Detector

from . import templates as T
from .actions import episode_action_texts
from .episodes import EpisodeRecord
from .samples import LITEVLP_CURRENT, LITEVLP_OBSERVATION, Sample, asset_image, asset_located, frame_image
from .scenes import Located, locate, scene_text

SCENE_LOC = "scene-loc"  # the format of vimagen's own scene_loc set
AUX_SETS = {
    "aux-b": ("obj_det", "obj_loc", "act_pred", "fut_pred"),
    "aux-d": ("obj_det", "obj_loc", "act_pred", "fut_pred", "spa_rel", "tmp_rel"),
    SCENE_LOC: ("scene_loc",),
}
TEXT_ONLY_SETS = AUX_SETS[SCENE_LOC]  # sets whose samples hold no image
MIX_FORMATS = ("aux-b", "aux-d")  # LLaRA's auxiliary formats, which its 1:1 mix with D-inBC (--mix) is made of
SPA_REL_ANSWER = (
    "{ego} is {lr} and {tb} from {ref} with 2d center distance (x,y) of <d>({dx:.3f}, {dy:.3f})</d> "
    "and euclidean center distance of <e>{dist:.3f}</e>."
)
TMP_REL_ANSWER = (
    "{change}2d center distance (x,y) of {ego} from {ref} changes by <d>({dx:.3f}, {dy:.3f})</d> and "
    "Euclidean center distance between them <e>{dist:.3f}</e>.\n"
)
TMP_REL_FARTHER = "{ref} moves far away from {ego}. "
TMP_REL_CLOSER = "{ref} moves closer to {ego}. "
TMP_REL_SAME = "The distance between {ref} and {ego} does not change. "


def set_rng(seed: int, name: str, episode: str) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(name.encode()), zlib.crc32(episode.encode())])


def _pick(rng: np.random.Generator, options: tuple[str, ...]) -> str:
    return options[int(rng.integers(len(options)))]


class _Images:
    """Per-episode cache of detections: every observation and every prompt asset, located once."""

    def __init__(self, ep: EpisodeRecord, detector: Detector):
        self.ep = ep
        self.frames = [locate(detector, f.segm_array(), ep.objects) for f in ep.frames]
        self.assets = [asset_located(a, detector) for a in ep.assets]

    def all(self) -> Iterator[tuple[int, object, list[Located]]]:
        """(step, image, located) for each observation, then each prompt asset (step -1)."""
        for t, found in enumerate(self.frames):
            yield t, frame_image(self.ep, t, "observation"), found
        for asset, found in zip(self.ep.assets, self.assets):
            yield -1, asset_image(self.ep, asset, "prompt_asset"), found


def _sample(
    ep: EpisodeRecord, name: str, step: int, image, human: str, answer: str, suffix: str = ""
) -> Sample:
    # LLaRA's id is "<set>/<episode>/<image file>"; sets with several samples per image add "#k".
    file = image.path.split("/", 1)[1]
    return Sample(
        f"{name}/{ep.key}/{file}{suffix}", name, ep.task, ep.partition, ep.key, step, [image], human, answer
    )


def obj_det(ep, images: _Images, rng) -> Iterator[Sample]:
    for step, image, found in images.all():
        yield _sample(ep, "obj_det", step, image, "<image>\n" + _pick(rng, T.OBJ_DET), scene_text(found))


def obj_loc(ep, images: _Images, rng) -> Iterator[Sample]:
    for step, image, found in images.all():
        for k, item in enumerate(found):
            human = "<image>\n" + _pick(rng, T.OBJ_LOC).replace("{object}", item.obj.text)
            yield _sample(ep, "obj_loc", step, image, human, item.text + ".", f"#{k}")


def scene_loc(ep, images: _Images, rng) -> Iterator[Sample]:
    """One sample per observation: one of its objects, drawn, asked about after the observations so far."""
    for t, found in enumerate(images.frames):
        if not found:
            continue
        item = found[int(rng.integers(len(found)))]
        observed = "".join(LITEVLP_OBSERVATION.format(step=j + 1) + scene_text(images.frames[j]) for j in range(t))
        observed += LITEVLP_CURRENT + scene_text(found)
        human = observed.lstrip("\n") + "\n" + T.SCENE_LOC.replace("{object}", item.obj.text)
        yield Sample(f"scene_loc/{ep.key}/{t}", "scene_loc", ep.task, ep.partition, ep.key, t, [], human,
                     item.text + ".")


def act_pred(ep, images: _Images, rng) -> Iterator[Sample]:
    acts = episode_action_texts(ep)
    for t in range(1, len(ep.frames)):
        question = _pick(rng, T.ACT_PRED).replace("{scene}", scene_text(images.frames[t]))
        human = "\n".join(["<image>", question, T.ACTION_FORMAT[ep.end_effector]])
        yield _sample(ep, "act_pred", t - 1, frame_image(ep, t - 1, "observation"), human, acts[t - 1])


def fut_pred(ep, images: _Images, rng) -> Iterator[Sample]:
    acts = episode_action_texts(ep)
    for t in range(1, len(ep.frames)):
        words = acts[t - 1][:-1].split()  # LLaRA: drop the final dot, lower-case the first word
        words[0] = words[0].lower()
        human = "<image>\n" + _pick(rng, T.FUT_PRED).replace("{pick up and drop}", " ".join(words))
        yield _sample(
            ep, "fut_pred", t - 1, frame_image(ep, t - 1, "observation"), human, scene_text(images.frames[t])
        )


def _by_name(found: list[Located]) -> dict[str, tuple[float, ...]]:
    # LLaRA keys objects by their text, so two objects of one look count once (the later box wins).
    out: dict[str, tuple[float, ...]] = {}
    for item in found:
        out[item.obj.text] = item.box
    return out


def _extent(box):
    cx, cy, w, h = box
    return cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2


def _relation(ego, ref) -> tuple[str, str]:
    """LLaRA's relation words (its own branches, including "horizontally" where "vertically" was meant)."""
    el, et, er, eb = _extent(ego)
    rl, rt, rr, rb = _extent(ref)
    if ego[0] < ref[0]:
        lr = T.LEFT if er < rr else T.H_CONTAINING
    else:
        lr = T.H_CONTAINING if el < rl else T.RIGHT
    if ego[1] < ref[1]:
        tb = T.TOP if eb < rb else T.V_CONTAINING
    else:
        tb = T.H_CONTAINING if et < rt else T.BOTTOM
    return lr, tb


def _with_examples(pairs: list[tuple[str, str]]) -> list[tuple[str, str]]:
    """Each question shows the previous pair's answer (the first the last one's) as its format example."""
    out = []
    for i, (q, a) in enumerate(pairs):
        example = pairs[i - 1][1]
        example = example.removesuffix(".")
        out.append((q.replace("{example}", example), a))
    return out


def spa_rel(ep, images: _Images, rng) -> Iterator[Sample]:
    for step, image, found in images.all():
        objs = _by_name(found)
        pairs = []
        for ego, eb in objs.items():
            for ref, rb in objs.items():
                if ego == ref:
                    continue
                lr, tb = _relation(eb, rb)
                dx, dy = eb[0] - rb[0], eb[1] - rb[1]
                q = "<image>\n" + _pick(rng, T.SPA_REL).replace("{Putego}", ego).replace("{Putref}", ref)
                a = SPA_REL_ANSWER.format(
                    ego=ego, lr=lr, tb=tb, ref=ref, dx=dx, dy=dy, dist=math.dist(eb[:2], rb[:2])
                )
                pairs.append((q, a))
        for k, (q, a) in enumerate(_with_examples(pairs)):
            yield _sample(ep, "spa_rel", step, image, q, a, f"#{k}")


def tmp_rel(ep, images: _Images, rng) -> Iterator[Sample]:
    for t in range(1, len(ep.frames)):
        before, after = _by_name(images.frames[t - 1]), _by_name(images.frames[t])
        names = [
            n for n in before if n in after
        ]  # LLaRA requires the same objects in both; we keep the common
        scene = scene_text(images.frames[t])
        pairs = []
        for ego in names:
            for ref in names:
                if ego == ref:
                    continue
                d1 = math.dist(before[ego][:2], before[ref][:2])
                d2 = math.dist(after[ego][:2], after[ref][:2])
                delta = d2 - d1
                dx = (after[ego][0] - after[ref][0]) - (before[ego][0] - before[ref][0])
                dy = (after[ego][1] - after[ref][1]) - (before[ego][1] - before[ref][1])
                change = (
                    TMP_REL_FARTHER if delta > 0.01 else TMP_REL_CLOSER if delta < -0.01 else TMP_REL_SAME
                )
                # "<image>/n" is LLaRA's own typo, kept: the model was trained on it.
                q = "<image>/n" + _pick(rng, T.TMP_REL).replace("{Putego}", ego).replace("{Putref}", ref)
                a = TMP_REL_ANSWER.format(
                    change=change.format(ref=ref, ego=ego), ego=ego, ref=ref, dx=dx, dy=dy, dist=delta
                )
                pairs.append((q, a))
        image = frame_image(ep, t - 1, "observation")
        for k, (q, a) in enumerate(_with_examples(pairs)):
            yield _sample(ep, "tmp_rel", t - 1, image, q.replace("{scene}", scene), a, f"#{k}")


BUILDERS = {
    "obj_det": obj_det,
    "obj_loc": obj_loc,
    "scene_loc": scene_loc,
    "act_pred": act_pred,
    "fut_pred": fut_pred,
    "spa_rel": spa_rel,
    "tmp_rel": tmp_rel,
}


def aux_samples(
    ep: EpisodeRecord, sets: tuple[str, ...], detector: Detector, seed: int = 0
) -> dict[str, list]:
    """The samples of each auxiliary set for one episode."""
    images = _Images(ep, detector)
    return {name: list(BUILDERS[name](ep, images, set_rng(seed, name, ep.key))) for name in sets}
