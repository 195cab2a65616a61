"""Retry samples: the request a policy gets after it missed, answered with the episode's own next action.

An oracle never misses, so every request in its episodes has the oracle's own actions as history. On the one-step
tasks (visual_manipulation, rotate, ...) the only request of an episode is the first, with no history at all, and
a policy trained on them has never seen a request with a history: after a first pick that misses, its second
answer holds no action (learn8 and learn10: 42 and 52 of 80 episodes ended that way) and the episode fails where
the step budget (8 actions) would allow another try.

For every action `i` of a suction episode, one more sample with a miss inserted before it: a pick on the bare
table, which grasps nothing (`vimagen.sim.effectors.pick_place` only lets the scene settle when no movable object
is under the point: objects move under a millimetre, a few dozen pixels change), a place anywhere and a turn. Its
history is actions 0..i-1 and that miss, its image is observation i (the scene the miss leaves as it was), its
answer the episode's own answer from action i on, numbered one later. The miss is written as `vimagen eval` writes
an executed answer into the history, and drawn from a generator of (episode, action), so a conversion is the same
on every run.

Sweeps (the spatula) get none: a sweep on the bare table is a miss only if its path touches nothing, which the
front view alone cannot tell.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vimagen.rng import stable_hash
from vimagen.sim.world import TABLE_ID  # also the table's segmentation value

from .actions import episode_action_texts, written_action_text
from .episodes import ConvertError, EpisodeRecord
from .geometry import X_BOUNDS, Y_BOUNDS, position_to_image, position_to_pixel
from .samples import Describer, Sample, answer_text, step_request

RETRY_SUFFIX = "-retry"  # a retry sample's set: its format's name and this
RETRY_FORMATS = ("d-inbc", "inbc", "litevlp-s")  # one image a request: the miss leaves it unchanged
RETRY_SETS = {fmt: fmt + RETRY_SUFFIX for fmt in RETRY_FORMATS}  # each format's retry set: d-inbc-retry, ...
MARGIN = 4  # pixels of bare table the miss's pick point keeps around it on every side
TRIES = 200


def missed_pick(ep: EpisodeRecord, step: int) -> tuple[tuple[float, float], tuple[float, float], int]:
    """(pick, place, clockwise degrees) of a miss before action `step`: the pick on bare table in observation
    `step`'s front segmentation, drawn from a generator of (episode, step)."""
    rng = np.random.default_rng([stable_hash("retry"), stable_hash(ep.key), step])
    segm = ep.frames[step].segm_array()
    for _ in range(TRIES):
        x, y = rng.uniform(*X_BOUNDS), rng.uniform(*Y_BOUNDS)
        col, row = position_to_pixel(x, y)
        window = segm[max(row - MARGIN, 0): row + MARGIN + 1, max(col - MARGIN, 0): col + MARGIN + 1]
        if window.size and (window == TABLE_ID).all():
            place = position_to_image(rng.uniform(*X_BOUNDS), rng.uniform(*Y_BOUNDS))
            return position_to_image(x, y), place, int(rng.integers(-180, 180))
    raise ConvertError(f"episode {ep.key}: observation {step} shows no bare table for a missed pick in "
                       f"{TRIES} tries")


def retry_samples(ep: EpisodeRecord, fmt: str, describer: Describer, answer: str = "multi") -> Iterator[Sample]:
    """One retry sample per action of a suction episode (none for the spatula's), in format `fmt` (one of
    RETRY_FORMATS), set RETRY_SETS[fmt]. `describer` is the episode's, shared with its main samples: the miss
    leaves every observation as it was, so their detections are the same."""
    if fmt not in RETRY_FORMATS:
        raise ConvertError(f"retry samples apply to {', '.join(RETRY_FORMATS)} (one image a request), not {fmt}")
    if ep.end_effector != "suction":
        return
    acts = episode_action_texts(ep)
    for i in range(len(acts)):
        pick, place, turn = missed_pick(ep, i)
        tried = [*acts[:i], written_action_text(pick, place, turn, ep.end_effector), *acts[i:]]
        request = step_request(ep, fmt, i, tried, describer, history=tried[: i + 1])
        yield Sample(f"{ep.key}_{i}_retry", RETRY_SETS[fmt], ep.task, ep.partition, ep.key, i, request.images,
                     request.human, answer_text(tried, i + 1, answer))
