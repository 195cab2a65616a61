"""`vimagen convert --retry-samples`: the request after a missed pick, answered with the episode's own action."""
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from converters.actions import action_text
from converters.episodes import decode_png, read_episodes
from converters.geometry import image_to_position
from converters.parse import first_step
from converters.retries import missed_pick
from vimagen.cli import app
from vimagen.records import IDENTITY, Action, yaw_quaternion
from vimagen.sim.episode import run_episode

runner = CliRunner()


def _rows(out):
    return [r for f in sorted(out.glob("*.parquet")) for r in pq.read_table(f).to_pylist()]


@pytest.fixture(scope="module")
def converted(small_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("retry")
    outs = {}
    for name, extra in (("plain", []), ("retry", ["--retry-samples"]), ("again", ["--retry-samples"])):
        result = runner.invoke(app, ["convert", str(small_dataset), "--format", "d-inbc", "--out",
                                     str(root / name), "--workers", "1", *extra])
        assert result.exit_code == 0, result.output
        outs[name] = root / name
    return outs


def test_one_retry_sample_per_suction_action_beside_the_plain_samples(converted, small_dataset):
    plain = {r["id"]: r for r in _rows(converted["plain"])}
    rows = _rows(converted["retry"])
    retries = [r for r in rows if r["set"] == "d-inbc-retry"]
    assert {r["id"]: r for r in rows if r["set"] == "d-inbc"} == plain  # the plain samples are untouched
    episodes = [ep for f in sorted(small_dataset.glob("*.parquet")) for ep in read_episodes(f)]
    suction = sum(len(ep.actions) for ep in episodes if ep.end_effector == "suction")
    assert len(retries) == suction > 0 and not any(r["task"] == "sweep_without_exceeding" for r in retries)
    for r in retries:
        own = plain[r["id"].removesuffix("_retry")]
        (human, gpt), (own_human, own_gpt) = ([c["value"] for c in x["conversations"]] for x in (r, own))
        assert r["images"] == own["images"] and r["step"] == own["step"]  # the same observation
        assert human.startswith(own_human)  # the same request, with one step more in its history: the miss
        added = human[len(own_human):].removeprefix("\nYou have finished: " if r["step"] == 0 else "\n")
        assert added.startswith(f"Step {r['step'] + 1}: Pick up the object at ") and "\n" not in added
        first_step(added.split(": ", 1)[1])  # written as an answer is: it parses
        # the answer is the episode's own, from this action on, numbered one later
        own_steps = own_gpt.split("\n")
        assert gpt.split("\n") == [f"Step {int(s.split(':')[0][5:]) + 1}:{s.split(':', 1)[1]}" for s in own_steps]


def test_the_missed_pick_lands_on_bare_table_and_moves_nothing(small_dataset, world):
    """The claim the samples rest on: executed in the simulator, the miss grasps nothing and the scene stays as it
    was (objects still settle a little while the effector waits: under a millimetre, a few dozen pixels)."""
    checked = 0
    for f in sorted(small_dataset.glob("*.parquet")):
        for ep in read_episodes(f, frame_segm=True):
            if ep.end_effector != "suction":
                continue
            pick, place, turn = missed_pick(ep, 0)
            assert missed_pick(ep, 0) == (pick, place, turn)  # drawn from (episode, action): the same every time
            col, row = int(pick[0] * 256), int(pick[1] * 128)
            assert decode_png(ep.frames[0].segm)[row, col] == 1  # the table
            miss = Action(image_to_position(*pick), image_to_position(*place), IDENTITY,
                          yaw_quaternion(np.radians(-turn)))
            assert "object" in action_text(miss, None, ep.end_effector)
            played = run_episode(world, ep.task, ep.partition, ep.seed, max_steps=1,
                                 policy=lambda state: miss if not state.actions else None)
            before, after = played.observations
            assert (before.rgb_front != after.rgb_front).any(axis=2).sum() < 100  # of 32768 pixels
            for o in played.objects:
                assert np.abs(np.subtract(o.pose_after.position, o.pose_before.position)).max() < 1e-3
            checked += 1
    assert checked >= 4


def test_retry_conversions_are_the_same_bytes_and_refuse_other_options(converted, small_dataset):
    assert _rows(converted["retry"]) == _rows(converted["again"])
    other = runner.invoke(app, ["convert", str(small_dataset), "--format", "d-inbc", "--out",
                                str(converted["plain"]), "--workers", "1", "--retry-samples"])
    assert other.exit_code == 2 and "retries" in other.output, other.output


@pytest.mark.parametrize("args", [["--format", "litevlp-m"], ["--format", "aux-b"]])
def test_retry_samples_apply_to_one_image_formats_only(small_dataset, tmp_path, args):
    out = tmp_path / "bad"
    result = runner.invoke(app, ["convert", str(small_dataset), *args, "--retry-samples", "--out", str(out)])
    assert result.exit_code == 2 and "--retry-samples applies to d-inbc, inbc, litevlp-s only" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not out.exists()
