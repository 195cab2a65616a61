"""`pick-on-named:SPEC`: the answers of the policy SPEC with the first step's pick moved onto the object the answer
names, at the centre of its box in the request's current detections. A diagnostic, not a policy to deploy.

The place stays as written. A learned policy's place is its guess of where the object goes, not a point tied to
its own pick. (Moving the place with the pick, as the oracle's place is its target plus the turned offset of its
pick from the object's centre, changed `pick-on-named:oracle` from 82 to 84 of 140: the offsets are 1-2 cm.)

What it measures: how much of a policy's failure is finding the object it chose. `vimagen first-actions` showed
policies that name the right object and pick elsewhere; this wrapper asks what they would achieve if the pick always
landed on the object they name. The box is the one a litevlp-m request's text gives for the current observation
(d-inbc's text does not describe it: the wrapper then reads what its detector found). Everything else of the
answer is the policy's own: the place, the rotation, an answer naming no object or an object not in view (left as
written), and every push (a spatula's answer names no object).

Box centres are not the oracle's pick points: a ring, a frame or a letter may have no surface at its centre, and the
front camera looks at the objects from the side, so a box centre read as a table point lies 1-2 cm from the
oracle's pick point. `pick-on-named:oracle` measures what picking at box centres itself loses: on the seven
long-horizon tasks it succeeds in 82 of 140 L1 episodes, the oracle in 139 (docs/learning/pick-on-named.md, stop
36). That is also about the most a policy gets by copying its request's box.
"""
from __future__ import annotations

from converters.parse import POINT, named_object
from vimagen.evaluation.policies.base import Policy, PolicyError, Request


def on_named(answer: str, request: Request) -> str:
    """`answer` with its first point set to the centre of the named object's box in the current observation."""
    name = named_object(answer)
    point = POINT.search(answer)
    observations = request.detections.observations
    if request.end_effector != "suction" or name is None or point is None or not observations:
        return answer
    boxes = [item.box for item in observations[max(observations)] if item.obj.text == f"<p>{name}</p>"]
    if not boxes:
        return answer
    cx, cy = boxes[0][:2]
    return f"{answer[: point.start()]}({cx:.3f}, {cy:.3f}){answer[point.end():]}"


class PickOnNamedPolicy:
    def __init__(self, inner: Policy):
        self.inner = inner
        self.uses_oracle = bool(getattr(inner, "uses_oracle", False))

    def __call__(self, request: Request) -> str:
        answer = self.inner(request)
        return on_named(answer, request) if isinstance(answer, str) else answer  # the loop reads any other as SPEC's

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()


def _inner(arg: str | None) -> str:
    if not arg:
        raise PolicyError("pick-on-named needs the policy it wraps: --policy pick-on-named:litevlp:CHECKPOINT")
    return arg


def check(arg: str | None, **options) -> None:
    from vimagen.evaluation.policies import check_policy

    check_policy(_inner(arg), **options)


def request_defaults(arg: str | None):
    from vimagen.evaluation.policies import request_defaults as inner_defaults

    return inner_defaults(_inner(arg))


def make_policy(arg: str | None = None, **options) -> PickOnNamedPolicy:
    from vimagen.evaluation.policies import load_policy

    return PickOnNamedPolicy(load_policy(_inner(arg), **options))
