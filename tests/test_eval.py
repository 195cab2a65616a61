"""Closed-loop evaluation: the oracle bar on a few seeds, requests equal to training samples, records, resume,
parse failures, bad input."""
import json
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from converters.episodes import decode_png, read_episodes
from converters.samples import main_samples
from detectors import ExactDetector, parse_noise
from vimagen.cli import app
from vimagen.evaluation.loop import EvalOptions, evaluate_episode
from vimagen.evaluation.policies import load_policy
from vimagen.recorder import ShardWriter
from vimagen.sim.episode import run_episode

runner = CliRunner()


@pytest.fixture(scope="module")
def oracle_eval(tmp_path_factory):
    """`vimagen eval --policy oracle` on one seed of every task of L1 and L4."""
    out = tmp_path_factory.mktemp("eval") / "oracle"
    args = ["eval", "--policy", "oracle", "--partitions", "L1,L4", "--episodes", "1", "--workers", "1",
            "--out", str(out)]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    return out, args, result.output


def test_oracle_eval_succeeds_without_parse_failures(oracle_eval):
    out, _, output = oracle_eval
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["partitions"]) == {"L1", "L4"}
    assert len(summary["partitions"]["L1"]["tasks"]) == 13 and len(summary["partitions"]["L4"]["tasks"]) == 4
    for part in summary["partitions"].values():
        assert part["parse_failures"] == 0
        assert part["success"] == 100.0, part["tasks"]
    assert "mean over tasks" in output and "| **mean over tasks** |" in (out / "summary.md").read_text()


def test_eval_records_are_a_dataset_that_show_draws(oracle_eval, tmp_path):
    from datasets import load_dataset

    out, _, _ = oracle_eval
    shards = sorted(str(p) for p in out.glob("*.parquet"))
    ds = load_dataset("parquet", data_files=shards, split="train")
    row = ds[0]
    assert row["success"] and row["parse_failures"] == 0 and row["policy"] == "oracle" and row["format"] == "d-inbc"
    # the default record holds what the policy saw: one front view per request, none after the last action
    assert row["steps"] == len(row["actions"]) == len(row["observations"]) == len(row["step_records"])
    assert all(o["rgb_front"] is not None and o["rgb_top"] is None for o in row["observations"])
    assert all(a["rgb_front"] is not None and a["rgb_top"] is None for a in row["prompt_assets"])
    first = row["step_records"][0]
    assert first["request_id"] == f"{row['episode_id']}_0" and first["answer"].startswith("Step 1: ")
    assert first["action"]["pose0_position"] is not None and first["latency_s"] >= 0
    png = tmp_path / "ep.png"
    result = runner.invoke(app, ["show", str(out), "--episode", "3", "--out", str(png)])
    assert result.exit_code == 0, result.output
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_a_policy_record_read_as_training_episodes_names_record_full(oracle_eval):
    from converters.episodes import DatasetError

    out, _, _ = oracle_eval
    with pytest.raises(DatasetError, match=r"1 observations for 1 actions .*vimagen eval --record full"):
        list(read_episodes(min(out.glob("visual_manipulation-*.parquet"))))


def test_eval_resumes_and_refuses_other_options(oracle_eval, monkeypatch):
    out, args, _ = oracle_eval
    shard = min(out.glob("*.parquet"))
    before = shard.stat().st_mtime_ns
    import vimagen.evaluation.policies as policies

    def no_load(spec, **options):
        raise AssertionError(f"a finished evaluation loaded its policy {spec}")

    with monkeypatch.context() as m:  # a finished run sees it has nothing to do before it loads the policy
        m.setattr(policies, "load_policy", no_load)
        again = runner.invoke(app, args)
    assert again.exit_code == 0 and "already complete" in again.output, again.output
    assert shard.stat().st_mtime_ns == before
    shard.unlink()  # a lost shard is evaluated again, the others kept
    again = runner.invoke(app, args)
    assert again.exit_code == 0 and shard.exists()
    other = runner.invoke(app, [*args[:-2], "--max-steps", "3", "--out", str(out)])
    assert other.exit_code == 2 and "other options" in other.output and "max_steps: 8 -> 3" in other.output
    other = runner.invoke(app, [*args, "--record", "full"])
    assert other.exit_code == 2 and "record: policy -> full" in other.output


def test_an_evaluation_made_before_record_was_an_option_resumes_as_full(oracle_eval, tmp_path):
    """eval.json written before --record has no such key: those runs recorded everything, so they resume with
    --record full and are refused, naming the option, with the new default."""
    import shutil

    out, args, _ = oracle_eval
    old = tmp_path / "old"
    shutil.copytree(out, old)
    meta = json.loads((old / "eval.json").read_text())
    del meta["config"]["record"]
    (old / "eval.json").write_text(json.dumps(meta))
    other = runner.invoke(app, [*args[:-1], str(old)])
    assert other.exit_code == 2 and "record: full -> policy" in other.output, other.output
    again = runner.invoke(app, [*args[:-1], str(old), "--record", "full"])
    assert again.exit_code == 0 and "already complete" in again.output, again.output


@pytest.mark.parametrize("task,partition", [("visual_manipulation", "L1"), ("rearrange", "L1"),
                                            ("follow_order", "L1"), ("sweep_without_exceeding", "L1")])
def test_the_policy_record_is_the_full_one_less_what_no_request_read(world, task, partition):
    """--record policy renders neither the top view nor the scene after the last action; the episode, its
    requests, answers and front views are those of --record full, byte for byte."""
    from vimagen.sim.world import VIEWS

    oracle = load_policy("oracle")
    seen = {"policy": [], "full": []}

    def policy(record):
        def answer(request):
            seen[record].append(request)
            return oracle(request)

        answer.uses_oracle = True  # the oracle plans from the hint the loop hands it
        return answer

    light = evaluate_episode(world, task, partition, 200_000, policy("policy"), EvalOptions("d-inbc"))
    full = evaluate_episode(world, task, partition, 200_000, policy("full"), EvalOptions("d-inbc", record="full"))
    assert world.views == VIEWS  # the world is handed back as it was lent
    assert light.success and full.success
    assert [s.answer for s in light.steps] == [s.answer for s in full.steps]
    assert [r.human for r in seen["policy"]] == [r.human for r in seen["full"]]
    assert all(np.array_equal(a, b) for ra, rb in zip(seen["policy"], seen["full"])
               for a, b in zip(ra.images, rb.images))
    assert len(full.episode.observations) == len(full.steps) + 1
    assert len(light.episode.observations) == len(light.steps)
    pairs = list(zip(light.episode.observations, full.episode.observations)) + \
        [(a.image, b.image) for a, b in zip(light.episode.prompt_assets, full.episode.prompt_assets)]
    for a, b in pairs:
        assert np.array_equal(a.rgb_front, b.rgb_front) and np.array_equal(a.segm_front, b.segm_front)
        assert a.rgb_top is None and a.segm_top is None and b.rgb_top is not None
    assert [o.pose_after for o in light.episode.objects] == [o.pose_after for o in full.episode.objects]


@pytest.mark.parametrize("task,partition", [("follow_order", "L1"), ("rearrange_then_restore", "L2"),
                                            ("twist", "L3")])
def test_requests_are_the_training_samples(world, tmp_path, task, partition):
    """The loop builds each step's request with the converters' own function: replaying a recorded episode's
    answers, every d-inbc request equals the training sample of that step, word for word."""
    episode = run_episode(world, task, partition, 200_000)
    assert episode.success
    with ShardWriter(tmp_path / "ep.parquet", {}) as w:
        w.write(episode)
    (record,) = read_episodes(tmp_path / "ep.parquet", asset_segm=True, frame_segm=True)
    samples = list(main_samples(record, "d-inbc", ExactDetector()))
    litevlp = list(main_samples(record, "litevlp-m", ExactDetector()))
    seen = []

    def replay(request):
        seen.append(request)
        return samples[request.step].answer

    result = evaluate_episode(world, task, partition, 200_000, replay, EvalOptions("d-inbc"))
    assert result.success and [r.human for r in seen] == [s.human for s in samples]
    assert [r.id for r in seen] == [s.id for s in samples]
    assert seen[0].image_roles == ("current",) and seen[0].images[0].shape == (128, 256, 3)
    assert seen[0].images[0].dtype == np.uint8
    assert np.array_equal(seen[0].images[0], decode_png(samples[0].images[0].data))  # what training decodes
    first = []
    evaluate_episode(world, task, partition, 200_000, lambda r: first.append(r) or "", EvalOptions("litevlp-m"))
    assert first[0].human == litevlp[0].human
    assert first[0].image_roles == tuple(i.role for i in litevlp[0].images)
    # the structured detections behind the text: every prompt asset, every observation so far
    assert set(seen[-1].detections.prompt) == {a.name for a in record.assets}
    assert sorted(seen[-1].detections.observations) == list(range(len(seen)))


def garbage(request):
    return "I would rather not move anything."


def test_parse_failures_are_recorded_never_hidden(world):
    failed = evaluate_episode(world, "rotate", "L1", 200_000, garbage, EvalOptions())
    assert not failed.success and failed.parse_failures == 1 and len(failed.steps) == 1
    assert failed.failure.startswith("parse failure at step 1: no action in the answer")
    assert failed.steps[0].answer == garbage(None) and failed.steps[0].action is None
    fallback = evaluate_episode(world, "rotate", "L1", 200_000, garbage, EvalOptions(on_parse_error="random",
                                                                                    max_steps=3))
    assert fallback.parse_failures == len(fallback.steps) and all(s.random_action for s in fallback.steps)
    again = evaluate_episode(world, "rotate", "L1", 200_000, garbage, EvalOptions(on_parse_error="random",
                                                                                 max_steps=3))
    assert [s.action for s in again.steps] == [s.action for s in fallback.steps]  # seeded random actions

    def crash(request):
        raise RuntimeError("model fell over")

    crashed = evaluate_episode(world, "rotate", "L1", 200_000, crash, EvalOptions())
    assert not crashed.success and crashed.failure == "policy error: RuntimeError: model fell over"


def test_user_callable_policy_and_the_budget(tmp_path, monkeypatch):
    (tmp_path / "mypolicies.py").write_text("def still(request):\n    return 'Step 1: <b>(0.5, 0.6)</b> "
                                            "<r>[0]</r> <b>(0.5, 0.6)</b>'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = tmp_path / "still"
    result = runner.invoke(app, ["eval", "--policy", "mypolicies:still", "--partitions", "L1", "--tasks", "rotate",
                                 "--episodes", "1", "--max-steps", "2", "--workers", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    row = pq.ParquetFile(next(out.glob("*.parquet"))).read(columns=["success", "failure", "steps"]).to_pylist()[0]
    assert row == {"success": False, "failure": "step budget spent", "steps": 2}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partitions"]["L1"]["budget_spent"] == {"rotate": [200000]}
    sys.modules.pop("mypolicies", None)


def test_a_package_registers_its_own_policy_as_an_entry_point(tmp_path, monkeypatch):
    """What `pip install` of a package whose pyproject.toml names a `vimagen.policies` entry point leaves: its
    dist-info, found on sys.path. A registered name whose module is absent is one line with its install hint."""
    from vimagen.evaluation.policies import PolicyError, registered

    (tmp_path / "their_policies.py").write_text("def make_policy(arg, **options):\n"
                                                "    return lambda request: f'fixed {arg}'\n")
    info = tmp_path / "their_policies-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: their-policies\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[vimagen.policies]\ntheirs = their_policies:make_policy\n"
                                           "gone = no_such_module_here:make_policy\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registered.cache_clear()
    try:
        assert {"oracle", "detector-oracle", "openai", "litevlp", "theirs"} <= set(registered())
        assert load_policy("theirs:7")(None) == "fixed 7"
        with pytest.raises(PolicyError, match="policy 'gone' cannot be loaded .*no_such_module_here"):
            load_policy("gone")
    finally:
        monkeypatch.undo()
        registered.cache_clear()
        sys.modules.pop("their_policies", None)
    assert "theirs" not in registered()


def test_noisy_detector_oracle_is_reproducible(world):
    options = EvalOptions(noise=parse_noise("loc=0.5,drop=0.2"))
    policy = load_policy("detector-oracle")
    a = evaluate_episode(world, "visual_manipulation", "L2", 200_001, policy, options)
    b = evaluate_episode(world, "visual_manipulation", "L2", 200_001, policy, options)
    assert [s.answer for s in a.steps] == [s.answer for s in b.steps] and a.success == b.success


@pytest.mark.parametrize("args,match", [
    (["--policy", "nope"], "unknown policy 'nope'"),
    (["--policy", "litevlp:/no/such/ckpt"], "policy 'litevlp'"),
    (["--policy", "openai:http://127.0.0.1:9/v1"], "cannot reach the OpenAI-compatible server"),
    (["--policy", "oracle", "--noise", "blur=0.2"], "unknown noise kind 'blur'"),
    (["--policy", "oracle", "--noise", "loc=-0.5"], ">= 0"),
    (["--policy", "oracle", "--partitions", "L4", "--tasks", "rotate"], "partition L4 has none of the tasks"),
    (["--policy", "oracle", "--partitions", "L7"], "unknown partition 'L7'"),
    (["--policy", "oracle", "--format", "vima"], "unknown format 'vima'"),
])
def test_bad_input_is_one_line_and_leaves_nothing(tmp_path, args, match):
    out = tmp_path / "out"
    result = runner.invoke(app, ["eval", *args, "--episodes", "1", "--workers", "1", "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert match in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert not out.exists()
