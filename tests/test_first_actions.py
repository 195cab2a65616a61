"""`vimagen first-actions`: each evaluated episode's first action against the oracle's in the same scene."""
import copy

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from vimagen.cli import app
from vimagen.evaluation import first_action as fa
from vimagen.sim.world import World

runner = CliRunner()
TASKS = "visual_manipulation,rearrange,sweep_without_exceeding"  # pick and place; a goal task; a push


@pytest.fixture(scope="module")
def oracle_eval(tmp_path_factory):
    out = tmp_path_factory.mktemp("first-actions") / "oracle"
    result = runner.invoke(app, ["eval", "--policy", "oracle", "--partitions", "L1", "--tasks", TASKS,
                                 "--episodes", "1", "--workers", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def world():
    return World()


def test_the_oracle_s_own_first_actions_are_the_oracle_s_first_object(oracle_eval, tmp_path):
    md = tmp_path / "first-actions.md"
    result = runner.invoke(app, ["first-actions", str(oracle_eval), "--out", str(md)])
    assert result.exit_code == 0, result.output
    text = md.read_text()
    assert text.startswith(fa.MARK)
    # rearrange too: its objects' pose_before is the goal, so the pick is read against the scene before action 1
    assert "| visual_manipulation | 1 | 1 | 0 | 0 | 0 |  |" in text and "| rearrange | 1 | 1 | 0 | 0 | 0 |  |" in text
    assert "| sweep_without_exceeding | 1 | 0 | 0 | 0 | 0 | 1 push |" in text
    assert "| **all** | 3 | 2 | 0 | 0 | 0 | 1 push | 0.0" in text  # picked (with the median errors), then named
    assert "| **all** | 3 | 2 | 0 | 0 | 0 | 1 push | 2 of 2 |" in text
    # the same command again rewrites its own file; other evaluations are refused, and so is a file not its own
    assert runner.invoke(app, ["first-actions", str(oracle_eval), "--out", str(md)]).exit_code == 0
    other = runner.invoke(app, ["first-actions", str(oracle_eval), str(oracle_eval), "--out", str(md)])
    assert other.exit_code == 2 and "holds the first actions of other evaluations" in other.output
    notes = tmp_path / "notes.md"
    notes.write_text("mine\n")
    mine = runner.invoke(app, ["first-actions", str(oracle_eval), "--out", str(notes)])
    assert mine.exit_code == 2 and "was not written by `vimagen first-actions`" in mine.output
    assert notes.read_text() == "mine\n"


def test_bad_inputs_are_one_line_errors(oracle_eval, tmp_path):
    not_eval = runner.invoke(app, ["first-actions", str(tmp_path)])
    assert not_eval.exit_code == 2 and "is not an evaluation" in not_eval.output
    inside = runner.invoke(app, ["first-actions", str(oracle_eval), "--out", str(oracle_eval / "fa.md")])
    assert inside.exit_code == 2 and "inside its own input" in inside.output
    assert not (oracle_eval / "fa.md").exists()


def _row(oracle_eval, task):
    shard = next(p for p in sorted(oracle_eval.glob("*.parquet")) if p.name.startswith(task))
    return pq.ParquetFile(shard).read(columns=list(fa.COLUMNS)).to_pylist()[0]


def test_each_class_of_pick_and_name(oracle_eval, world):
    row = _row(oracle_eval, "visual_manipulation")
    episode, starts = fa.oracle_episode(world, row["task"], row["partition"], row["seed"])
    moved = {a.obj_id for a in episode.actions}
    left = next(o for o in episode.objects if o.obj_id not in moved)

    def variant(pick=None, name=None, action=True):
        r = copy.deepcopy(row)
        step = r["step_records"][0]
        if not action:
            step["action"] = None
        if pick is not None:
            step["action"]["pose0_position"] = list(pick)
        if name is not None:
            step["answer"] = f"Step 1: Pick up the <p>{name}</p> at <b>(0.5, 0.5)</b>, rotate <r>[0]</r> degrees, " \
                             "and drop it at <b>(0.5, 0.5)</b>."
        return fa.attribute(r, episode, starts)

    as_is = variant()
    assert (as_is.picked, as_is.named) == (fa.FIRST, fa.FIRST) and as_is.pick_error_m < 0.01
    wrong = variant(pick=starts[left.obj_id], name=left.description)
    assert (wrong.picked, wrong.named) == (fa.LEFT, fa.LEFT) and wrong.pick_error_m > fa.NEAR_M
    far = np.asarray(starts[left.obj_id]) + 10  # off the table: near no object
    lost = variant(pick=far, name="golden teapot")
    assert (lost.picked, lost.named) == (fa.NONE, fa.NONE)
    unread = variant(action=False)
    assert (unread.picked, unread.named, unread.pick_error_m) == (fa.UNPARSED, fa.UNPARSED, None)
    # the right object named, the pick on another: the named object's own pick is what is missing
    first = next(o for o in episode.objects if o.obj_id == episode.actions[0].obj_id)
    astray = variant(pick=starts[left.obj_id], name=first.description)
    assert (astray.picked, astray.named, astray.on_named) == (fa.LEFT, fa.FIRST, False)
    assert (as_is.on_named, wrong.on_named, lost.on_named, unread.on_named) == (True, True, None, None)
    tables = fa.by_task([as_is, wrong, lost, unread, astray])
    assert [t.task for t in tables] == ["visual_manipulation", "all"]
    assert tables[-1].picked == {fa.FIRST: 1, fa.LEFT: 2, fa.NONE: 1, fa.UNPARSED: 1}
    assert (tables[-1].on_named, tables[-1].naming) == (2, 3)
    assert "| **all** | 5 | 2 | 0 | 1 | 1 | 1 unparsed | 2 of 3 |" in fa.markdown(tables)


def test_the_named_object_is_the_first_step_s():
    answer = ("Step 1: Pick up the <p>red block</p> at <b>(0.1, 0.2)</b>, rotate <r>[0]</r> degrees, and drop it "
              "at <b>(0.3, 0.4)</b>.\nStep 2: Pick up the <p>blue heart</p> at <b>(0.5, 0.6)</b>, ...")
    assert fa.named_object(answer) == "red block"
    assert fa.named_object("Step 1: Pick up the object at <b>(0.1, 0.2)</b> ... <p>blue heart</p>") is None
