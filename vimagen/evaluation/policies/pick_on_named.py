"""`pick-on-named:SPEC`: the answers of the policy SPEC with the first step's pick moved onto the object the answer
names, at the centre of its box in the request's current detections. A diagnostic, not a policy to deploy.

What it measures: how much of a policy's failure is finding the object it chose. `vimagen first-actions` showed
policies that name the right object and pick elsewhere; this wrapper asks what they would achieve if the pick always
landed on the object they name. The box is the one a litevlp-m request's text gives for the current observation
(d-inbc's text does not describe it: the wrapper then reads what its detector found). Everything else of the
answer is the policy's own: the place, the rotation, an answer naming no object or an object not in view (left as
written), and every push (a spatula's answer names no object).

Box centres are not the oracle's pick points: a ring, a frame or a letter may have no surface at its centre.
`pick-on-named:oracle` measures what picking at box centres itself loses.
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
        return on_named(answer if isinstance(answer, str) else "", request)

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
