"""`pick-on-named:SPEC`: another policy's answers with the first pick moved onto the object the answer names."""
import dataclasses
import re

from typer.testing import CliRunner

from converters.parse import POINT, named_object
from vimagen.cli import app
from vimagen.evaluation.loop import EvalOptions, evaluate_episode
from vimagen.evaluation.policies import load_policy
from vimagen.evaluation.policies.oracle import OraclePolicy
from vimagen.evaluation.policies.pick_on_named import PickOnNamedPolicy, on_named

SEED = 200_000


class NamesRightPicksWrong:
    """The oracle's answer with its pick on the table's corner: the right object named, the pick not on it."""

    uses_oracle = True

    def __init__(self):
        self.requests = []

    def __call__(self, request):
        self.requests.append(request)
        answer = OraclePolicy()(request)
        point = POINT.search(answer)
        return answer[: point.start()] + "(0.020, 0.020)" + answer[point.end():]


def test_the_pick_moves_to_the_named_object_s_box_and_the_episode_then_succeeds(world):
    options = EvalOptions(format="litevlp-m")
    wrong = NamesRightPicksWrong()
    missed = evaluate_episode(world, "visual_manipulation", "L1", SEED, wrong, options)
    assert not missed.success
    moved = evaluate_episode(world, "visual_manipulation", "L1", SEED, PickOnNamedPolicy(NamesRightPicksWrong()),
                             options)
    assert moved.success and len(moved.steps) == 1
    answer, request = moved.steps[0].answer, wrong.requests[0]  # the same scene: the same seed's first request
    name = named_object(answer)
    box = next(item.box for item in request.detections.observations[0] if item.obj.text == f"<p>{name}</p>")
    assert POINT.search(answer).group(0) == f"({box[0]:.3f}, {box[1]:.3f})"
    # litevlp-m's request says the same box in its text: a copy from the request would do.
    assert re.search(rf"Current observation: .*<p>{name}</p> at <b>\({box[0]:.3f}, {box[1]:.3f}\)",
                     request.human, re.S)
    # Left as written: pushes, and answers that name no object in view.
    assert on_named(answer, dataclasses.replace(request, end_effector="spatula")) == answer
    nameless = "Step 1: Pick up the object at <b>(0.020, 0.020)</b>, rotate <r>[0]</r> degrees, and drop it at ..."
    assert on_named(nameless, request) == nameless
    absent = nameless.replace("the object", "the <p>purple unicorn</p>")
    assert on_named(absent, request) == absent


def test_the_wrapped_policy_is_named_by_its_spec_and_a_missing_one_is_refused(tmp_path):
    assert isinstance(load_policy("pick-on-named:oracle"), PickOnNamedPolicy)
    assert load_policy("pick-on-named:oracle").uses_oracle  # the oracle it wraps still gets its hint
    for spec, message in (("pick-on-named", "pick-on-named needs the policy it wraps"),
                          ("pick-on-named:nosuch", "unknown policy 'nosuch'")):
        result = CliRunner().invoke(app, ["eval", "--policy", spec, "--tasks", "rotate", "--partitions", "L1",
                                          "--episodes", "1", "--out", str(tmp_path / "out")])
        assert result.exit_code == 2 and message in result.output, result.output
        assert not (tmp_path / "out").exists()
