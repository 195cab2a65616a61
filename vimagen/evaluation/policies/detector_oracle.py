"""`detector-oracle`: the oracle's plan with every location taken from detector boxes.

The oracle decides which object to move, where to and by how much to turn; every pixel location of the answer is
then re-anchored on a box of the request's detections (same detector and noise as the request's text):
- pick: the box of the object to move in the current observation;
- place: the box of its target, which is whichever reference lies nearest the oracle's place point: another
  object in the current observation (the base: a bowl, a pan, a zone), the moved object in a goal scene of the
  prompt (rearrange, follow_order, follow_motion's frames) or in an earlier observation (restore), or the moved
  object itself in the current observation (rotate and twist turn in place).
A location is the reference's detected box centre plus the oracle's offset from that reference's exact box centre
(noise-free, same image). The offset is zero where the oracle picks at the box centre; it is what keeps the pick on
the object where the box centre is not on it: the hole of a ring or a frame, the gap of a letter (C, L, U, V, ...),
the empty middle of a container, and a sweep's start behind the object. So with exact boxes the answer is the
oracle's (up to the text's pixel rounding) and under noise every location moves exactly with its box: the curve of a
sweep is what perception noise alone costs a policy that reasons perfectly.

An object the detector missed (drop noise) is looked up in the most recent earlier observation, then in the goal
scenes; when no box of it exists, the answer says so and holds no action (a recorded parse failure).
"""
from __future__ import annotations

from converters.actions import rotation_degrees
from converters.geometry import HEIGHT, WIDTH, position_to_subpixel
from converters.templates import ACTION
from vimagen.evaluation.policies.base import Detections, Located, Request

_NOT_FOUND = "The object to move was not detected: no action."


def _centre(item: Located) -> tuple[float, float]:
    return item.box[0], item.box[1]


def _find(items, obj_id: int) -> Located | None:
    for item in items:
        if item.obj.obj_id == obj_id:
            return item
    return None


def _references(exact: Detections, noisy: Detections, step: int, obj_id: int, goals: list[str]):
    """(exact box, detected box or None) of every place the target may be read from."""
    refs = []
    for item in exact.observations.get(step, ()):  # other objects now (bases) and the object itself (in place)
        refs.append((item, _find(noisy.observations.get(step, ()), item.obj.obj_id)))
    for name in goals:  # the object in the goal scenes
        e = _find(exact.prompt.get(name, ()), obj_id)
        if e is not None:
            refs.append((e, _find(noisy.prompt.get(name, ()), obj_id)))
    for t in range(step):  # the object where it was (restore)
        e = _find(exact.observations.get(t, ()), obj_id)
        if e is not None:
            refs.append((e, _find(noisy.observations.get(t, ()), obj_id)))
    return refs


def _detected(noisy: Detections, step: int, obj_id: int, goals: list[str]) -> Located | None:
    """The object's box now, else in the latest earlier observation, else in a goal scene."""
    for t in range(step, -1, -1):
        found = _find(noisy.observations.get(t, ()), obj_id)
        if found is not None:
            return found
    for name in goals:
        found = _find(noisy.prompt.get(name, ()), obj_id)
        if found is not None:
            return found
    return None


class DetectorOraclePolicy:
    uses_oracle = True

    def __call__(self, request: Request) -> str:
        hint, step = request.oracle, request.step
        action, exact, noisy = hint.action, hint.exact, request.detections
        # Scene-type assets share the observations' camera; object assets are lone renders in another frame.
        goals = [name for name in request.scene_assets if name in exact.prompt]
        pick_uv = _uv(action.pose0_position)
        place_uv = _uv(action.pose1_position)
        own = _find(exact.observations.get(step, ()), action.obj_id)
        seen = _detected(noisy, step, action.obj_id, goals)
        if own is None or seen is None:
            return _NOT_FOUND
        pick = _moved(pick_uv, own, seen)
        refs = [(e, n) for e, n in _references(exact, noisy, step, action.obj_id, goals) if n is not None]
        if not refs:
            return _NOT_FOUND
        ref_exact, ref_seen = min(refs, key=lambda r: _dist2(_centre(r[0]), place_uv))
        place = _moved(place_uv, ref_exact, ref_seen)
        rot = 0 if request.end_effector == "spatula" else -rotation_degrees(action)
        name = seen.obj.text
        text = ACTION[request.end_effector].format(obj=name, x0=pick[0], y0=pick[1], rot=rot, x1=place[0],
                                                   y1=place[1])
        return f"Step {step + 1}: {text}"


def _uv(position) -> tuple[float, float]:
    col, row = position_to_subpixel(*position)
    return col / WIDTH, row / HEIGHT


def _moved(point, exact: Located, seen: Located) -> tuple[float, float]:
    """`point` moved with its reference box: the detected centre plus the point's offset from the exact centre."""
    (ex, ey), (sx, sy) = _centre(exact), _centre(seen)
    return (min(max(sx + point[0] - ex, 0.0), 1.0), min(max(sy + point[1] - ey, 0.0), 1.0))


def _dist2(a, b) -> float:
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2


def make_policy(arg: str | None = None, **options) -> DetectorOraclePolicy:
    return DetectorOraclePolicy()
