"""`oracle`: the scripted oracle's next action, written with the answer template and read back by the parser.

The upper bound of every evaluation: what is lost here is lost by the text round trip itself (pixel truncation,
whole degrees), not by any model. It proves the evaluation path end to end.
"""
from __future__ import annotations

from converters.actions import action_text
from converters.episodes import ObjectName
from vimagen.evaluation.policies.base import Request


def object_name(request: Request, obj_id: int) -> ObjectName | None:
    """The object's name as the current observation's exact detections give it (None if it is not seen)."""
    for item in request.oracle.exact.observations.get(request.step, ()):
        if item.obj.obj_id == obj_id:
            return item.obj
    return None


class OraclePolicy:
    uses_oracle = True

    def __call__(self, request: Request) -> str:
        action = request.oracle.action
        return f"Step {request.step + 1}: " + action_text(action, object_name(request, action.obj_id),
                                                          request.end_effector)


def make_policy(arg: str | None = None, **options) -> OraclePolicy:
    return OraclePolicy()
