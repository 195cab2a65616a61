"""`vimagen convert --retry-samples`: the request after a missed pick, answered with the episode's own action."""
import json
import re
from dataclasses import replace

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
            for m in range(3):  # every miss of a retry sample with several: on the table, drawn apart
                col, row = (int(v * n) for v, n in zip(missed_pick(ep, 0, m)[0], (256, 128)))
                assert decode_png(ep.frames[0].segm)[row, col] == 1  # the table
            assert len({missed_pick(ep, 0, m) for m in range(3)}) == 3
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


def _shard_bytes(out):
    return [f.read_bytes() for f in sorted(out.glob("*.parquet"))]


@pytest.fixture(scope="module")
def litevlp_m_retries(small_dataset, tmp_path_factory):
    """small_dataset in litevlp-m with retry samples of 1-3 misses, converted twice, and d-inbc with the same."""
    root = tmp_path_factory.mktemp("retry-m")
    outs = {}
    for name, fmt in (("m", "litevlp-m"), ("m-again", "litevlp-m"), ("d", "d-inbc")):
        result = runner.invoke(app, ["convert", str(small_dataset), "--format", fmt, "--out", str(root / name),
                                     "--workers", "1", "--retry-samples", "--retry-misses", "3"])
        assert result.exit_code == 0, result.output
        outs[name] = root / name
    return outs


def test_litevlp_m_retry_samples_repeat_the_missed_observation_in_the_history(litevlp_m_retries, litevlp_m):
    """A miss leaves the scene as it was: after k misses before action i the history images are observations
    0..i-1 and then i once per miss (the last max_history of them), the current image is observation i, and the
    history text ends with the k misses."""
    plain = {r["id"]: r for r in _rows(litevlp_m)}
    rows = _rows(litevlp_m_retries["m"])
    assert {r["id"]: r for r in rows if r["set"] == "litevlp-m"} == plain  # the main samples are untouched
    retries = [r for r in rows if r["set"] == "litevlp-m-retry"]
    suction = [r for r in plain.values() if r["task"] != "sweep_without_exceeding"]
    assert len(retries) == 3 * len(suction) > 0
    assert max(r["step"] for r in retries) >= 1  # follow_order's later actions: histories with actions and misses
    for r in retries:
        base, _, kind = r["id"].rpartition("_")
        k, i, own = int(kind.removeprefix("retry") or 1), r["step"], plain[base]
        episode = own["images"][-1]["path"].rsplit("/", 2)[0]
        goals = [im["path"] for im, role in zip(own["images"], own["image_roles"]) if role == "goal"]
        seen = [*range(i), *[i] * k][-4:]
        assert [im["path"] for im in r["images"]] == goals + [f"{episode}/rgb_front/{t}.jpg" for t in [*seen, i]]
        assert r["image_roles"] == ["goal"] * len(goals) + ["history"] * len(seen) + ["current"]
        human, gpt = (c["value"] for c in r["conversations"])
        own_human, own_gpt = (c["value"] for c in own["conversations"])
        missed = re.findall(r"Step (\d+): (Pick up the object at [^\n]*)", human)[i:]
        assert [int(n) for n, _ in missed] == list(range(i + 1, i + k + 1))
        for _, text in missed:
            first_step(text)  # written as an answer is: it parses
        assert human.count("Observation before step") == len(seen) and "Current observation" in human
        assert gpt.split("\n") == [f"Step {int(s.split(':')[0][5:]) + k}:{s.split(':', 1)[1]}"
                                   for s in own_gpt.split("\n")]


def test_litevlp_m_retry_request_is_what_eval_asks_after_the_misses(small_dataset):
    """The sample is the request `vimagen eval` builds when the misses were executed and observation i came back
    after each (eval's episode record, its frames the observations seen), text for text; here with 2 history
    images, fewer than the steps before the current one."""
    from converters.perception import Perception
    from converters.retries import retry_samples
    from converters.samples import Describer, step_request
    from detectors import ExactDetector

    checked = 0
    for f in sorted(small_dataset.glob("*.parquet")):
        for ep in read_episodes(f, frame_segm=True, asset_segm=True, asset_rgb=True):
            describer = Describer(ep, Perception(ExactDetector()))
            for sample in retry_samples(ep, "litevlp-m", describer, max_history=2, misses=3):
                i, k = sample.step, int(sample.id.rpartition("_")[2].removeprefix("retry") or 1)
                history = sample.human.split("You have finished: ", 1)[1]
                acts = [a.split(": ", 1)[1] for a in re.findall(r"Step \d+: [^\n]*", history)][: i + k]
                live = replace(ep, frames=[*ep.frames[:i], *[ep.frames[i]] * (k + 1)])
                asked = step_request(live, "litevlp-m", i + k, acts, Describer(live, Perception(ExactDetector())),
                                     max_history=2)
                assert asked.human == sample.human
                assert [im.data for im in asked.images] == [im.data for im in sample.images]
                checked += 1
    assert checked >= 10


def test_retry_conversions_with_several_misses_are_the_same_bytes_and_keep_the_first_miss(litevlp_m_retries,
                                                                                          converted):
    assert _shard_bytes(litevlp_m_retries["m"]) == _shard_bytes(litevlp_m_retries["m-again"])
    three = {r["id"]: r for r in _rows(litevlp_m_retries["d"])}
    one = {r["id"]: r for r in _rows(converted["retry"])}
    assert {i: r for i, r in three.items() if not i.endswith(("retry2", "retry3"))} == one  # 1 miss: as before
    for i, r in one.items():
        if r["set"] != "d-inbc-retry":
            continue
        humans = [three[i + suffix]["conversations"][0]["value"] for suffix in ("", "2", "3")]
        assert humans[1].startswith(humans[0]) and humans[2].startswith(humans[1])  # each one miss more
        misses = [h.rsplit("\n", 1)[-1].split(": ", 1)[1] for h in humans]
        assert len(set(misses)) == 3  # each miss drawn apart
    meta = json.loads((litevlp_m_retries["d"] / "meta.json").read_text())
    assert meta["options"]["retry_misses"] == 3 and "retry_misses" not in json.loads(
        (converted["retry"] / "meta.json").read_text())["options"]


def test_retry_counts_one_draws_one_count_per_action_from_the_samples_of_each(litevlp_m_retries, converted,
                                                                             small_dataset, tmp_path):
    """--retry-counts one: per action one retry sample, the one of `each` with the count drawn for that action (the
    same misses), so the set is as large as with one miss; the draw is the same on every run."""
    each = {r["id"]: r for r in _rows(litevlp_m_retries["d"])}  # d-inbc, 1-3 misses, a sample for each count
    outs = []
    for name in ("one", "one-again"):
        result = runner.invoke(app, ["convert", str(small_dataset), "--format", "d-inbc", "--out", str(tmp_path / name),
                                     "--workers", "1", "--retry-samples", "--retry-misses", "3", "--retry-counts",
                                     "one"])
        assert result.exit_code == 0, result.output
        outs.append(tmp_path / name)
    assert _shard_bytes(outs[0]) == _shard_bytes(outs[1])
    rows = _rows(outs[0])
    retries = [r for r in rows if r["set"] == "d-inbc-retry"]
    one_miss = [r for r in _rows(converted["retry"]) if r["set"] == "d-inbc-retry"]
    assert len(retries) == len(one_miss) > 0
    assert {r["id"].rpartition("_")[0] for r in retries} == {r["id"].rpartition("_")[0] for r in one_miss}
    assert all(r == each[r["id"]] for r in rows)  # each sample is `each`'s of its count
    counts = {r["id"].rpartition("_")[2] for r in retries}
    assert len(counts) >= 2 and counts <= {"retry", "retry2", "retry3"}  # counts are drawn, not all the same
    meta = json.loads((outs[0] / "meta.json").read_text())["options"]
    assert meta["retry_counts"] == "one" and "retry_counts" not in json.loads(
        (litevlp_m_retries["d"] / "meta.json").read_text())["options"]


@pytest.mark.parametrize("args, message", [
    (["--format", "d-inbc", "--retry-samples", "--retry-counts", "one"],
     "--retry-counts goes with --retry-samples and --retry-misses above 1"),
    (["--format", "d-inbc", "--retry-samples", "--retry-misses", "2", "--retry-counts", "two"],
     "unknown retry counts 'two' (--retry-counts); choose one of each, one"),
    (["--format", "aux-b", "--retry-samples"], "--retry-samples applies to the main formats (d-inbc, inbc, "
                                               "litevlp-s, litevlp-m) only"),
    (["--format", "d-inbc", "--retry-misses", "2"], "--retry-misses must be >= 1 and goes with --retry-samples"),
    (["--format", "d-inbc", "--retry-samples", "--retry-misses", "0"], "--retry-misses must be >= 1"),
])
def test_retry_samples_apply_to_the_main_formats_only(small_dataset, tmp_path, args, message):
    out = tmp_path / "bad"
    result = runner.invoke(app, ["convert", str(small_dataset), *args, "--out", str(out)])
    assert result.exit_code == 2 and message in result.output
    assert len(result.output.strip().splitlines()) == 1 and not out.exists()
