"""Retry samples: the request a policy gets after it missed, answered with the episode's own next action.

An oracle never misses, so every request in its episodes has the oracle's own actions as history. On the one-step
tasks (visual_manipulation, rotate, ...) the only request of an episode is the first, with no history at all, and
a policy trained on them has never seen a request with a history: after a first pick that misses, its second
answer holds no action (learn8 and learn10: 42 and 52 of 80 episodes ended that way) and the episode fails where
the step budget (8 actions) would allow another try. A policy that misses again and again meets requests after
more misses than one (most failures left were answers that do not parse at the 4th-8th request).

For every action `i` of a suction episode and every count k = 1 .. `misses` (`counts` "each"), or one count k
drawn from 1 .. `misses` per action (`counts` "one": as many samples as with one miss, so the mix and the step
cost stay near the default's), one more sample with k misses inserted before it: each a pick on the bare table,
which grasps nothing (`vimagen.sim.effectors.pick_place` only lets the scene settle when no movable object is
under the point: objects move under a millimetre, a few dozen pixels change), a place anywhere and a turn. Its
history is actions 0..i-1 and the k misses; as the misses leave the scene as it was, every request from the first
miss on sees observation i: the image of the single-image formats, and litevlp-m's history images, where
observation i repeats once per miss (`step_request`'s `seen`). Its answer is the episode's own answer from action i
on, numbered k later. A miss is written as `vimagen eval` writes an executed answer into the history, and drawn
from a generator of (episode, action, miss), so a conversion is the same on every run; the first miss's draw is
the one conversions made before several misses had. The drawn count comes from a generator of (episode, action).

Sweeps (the spatula) get none: a sweep on the bare table is a miss only if its path touches nothing, which the
front view alone cannot tell, and a push that touches an object moves the scene (it is no longer the observation
the sample would show).
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from vimagen.rng import stable_hash
from vimagen.sim.world import TABLE_ID  # also the table's segmentation value

from .actions import episode_action_texts, written_action_text
from .episodes import ConvertError, EpisodeRecord
from .geometry import X_BOUNDS, Y_BOUNDS, position_to_image, position_to_pixel
from .samples import MAIN_FORMATS, Describer, Sample, answer_text, step_request

RETRY_SUFFIX = "-retry"  # a retry sample's set: its format's name and this
RETRY_COUNTS = ("each", "one")  # per action: a sample for each miss count 1..N, or one with a count drawn from 1..N
RETRY_FORMATS = MAIN_FORMATS  # a miss leaves the scene as it was, so every main format has its retry samples
RETRY_SETS = {fmt: fmt + RETRY_SUFFIX for fmt in RETRY_FORMATS}  # each format's retry set: d-inbc-retry, ...
MARGIN = 4  # pixels of bare table the miss's pick point keeps around it on every side
TRIES = 200


def missed_pick(ep: EpisodeRecord, step: int, miss: int = 0) -> tuple[tuple[float, float], tuple[float, float], int]:
    """(pick, place, clockwise degrees) of miss `miss` (0: the first) before action `step`: the pick on bare table
    in observation `step`'s front segmentation, drawn from a generator of (episode, step, miss)."""
    rng = np.random.default_rng([stable_hash("retry"), stable_hash(ep.key), step, *([miss] if miss else [])])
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


def check_retry_counts(counts: str) -> None:
    if counts not in RETRY_COUNTS:
        raise ConvertError(f"unknown retry counts {counts!r} (--retry-counts); choose one of "
                           f"{', '.join(RETRY_COUNTS)}")


def miss_counts(ep: EpisodeRecord, step: int, misses: int, counts: str) -> range | tuple[int]:
    """The miss counts of action `step`'s retry samples: each of 1 .. `misses`, or (`counts` "one", checked by
    the caller) one of them drawn from a generator of (episode, step)."""
    if counts == "each" or misses == 1:
        return range(1, misses + 1)
    rng = np.random.default_rng([stable_hash("retry-count"), stable_hash(ep.key), step])
    return (int(rng.integers(1, misses + 1)),)


def retry_samples(ep: EpisodeRecord, fmt: str, describer: Describer, answer: str = "multi",
                  image_order: str = "collection", max_history: int = 4, misses: int = 1,
                  counts: str = "each") -> Iterator[Sample]:
    """Per action of a suction episode (none for the spatula's), a retry sample for each of its `miss_counts`
    (`counts` "each": every count 1 .. `misses`), in format `fmt` (one of RETRY_FORMATS; `image_order` and
    `max_history` as in its main samples), set RETRY_SETS[fmt]. `describer` is the episode's, shared with its main
    samples: the misses leave every observation as it was, so their detections are the same."""
    if fmt not in RETRY_FORMATS:
        raise ConvertError(f"retry samples apply to the main formats ({', '.join(RETRY_FORMATS)}), not {fmt}")
    if misses < 1:
        raise ConvertError(f"retry samples hold at least one miss (got {misses})")
    check_retry_counts(counts)
    if ep.end_effector != "suction":
        return
    acts = episode_action_texts(ep)
    for i in range(len(acts)):
        ks = miss_counts(ep, i, misses, counts)  # each miss is its own draw: only those shown are made
        missed = [written_action_text(*missed_pick(ep, i, m), ep.end_effector) for m in range(max(ks))]
        for k in ks:
            tried = [*acts[:i], *missed[:k], *acts[i:]]
            request = step_request(ep, fmt, i, tried, describer, image_order, max_history,
                                   history=tried[: i + k], seen=[*range(i), *[i] * (k + 1)])
            yield Sample(f"{ep.key}_{i}_retry{k if k > 1 else ''}", RETRY_SETS[fmt], ep.task, ep.partition, ep.key,
                         i, request.images, request.human, answer_text(tried, i + k, answer))
