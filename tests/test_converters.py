import json
import math
import pickle
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from converters.auxiliary import aux_samples
from converters.convert import ConvertOptions, convert_dataset
from converters.episodes import AssetRecord, ConvertError, EpisodeRecord, ObjectName, View
from converters.geometry import box_numbers, box_text, image_to_position, position_to_image
from converters.parse import AnswerError, answer_actions, first_action, parse_answer
from converters.samples import main_samples
from converters.validate import validate_converted
from detectors import ExactDetector
from vimagen.cli import app
from vimagen.records import Action, quaternion_yaw, yaw_quaternion

# Word for word from LLaRA (datasets/convert_vima.ipynb), written out apart from converters/templates.py.
SUCTION_FORMAT = (
    "Every action you take must include two locations in the format of <b>(x, y)</b> and one clockwise "
    "rotation angle in the format of <r>[r]</r>. The first location is the image coordinate where you use a "
    "suction cup to pick up the object, and the second location is where you place the object.The image "
    "coordinate ranges from 0 to 1. The rotation angle indicates how many degrees you rotate the object "
    "clockwise, and it ranges from -359 to 359."
)
SPATULA_FORMAT = (
    "Every action you take must include two locations in the format of <b>(x, y)</b> and one clockwise "
    "rotation angle in the format of <r>[r]</r>. The first location is the image coordinate where you start "
    "to sweep the object using a spatula, and the second location is where you stop sweeping. The image "
    "coordinate ranges from 0 to 1. The rotation angle indicates how many degrees you rotate the spatula "
    "clockwise, and it ranges from -359 to 359."
)
V = ObjectName(5, "letter V", "red and purple stripe")
BOWL = ObjectName(6, "bowl", "wooden")


def png(image: np.ndarray) -> bytes:
    return cv2.imencode(".png", image)[1].tobytes()


def segm(*boxes) -> bytes:
    """A segmentation PNG with each (obj_id, rows, cols) rectangle painted in."""
    s = np.full((128, 256), 255, np.uint8)
    for obj_id, (r0, r1), (c0, c1) in boxes:
        s[r0 : r1 + 1, c0 : c1 + 1] = obj_id
    return png(s)


RGB = png(np.zeros((128, 256, 3), np.uint8))


def synthetic_episode(end_effector="suction", scene=False) -> EpisodeRecord:
    v_box, bowl_box = (5, (64, 88), (118, 138)), (6, (40, 60), (50, 90))
    if scene:
        prompt = "Rearrange to this {scene} then restore."
        assets = [AssetRecord("scene", "scene", [V, BOWL], View(RGB, segm(v_box, bowl_box)))]
    else:
        prompt = "Put the {dragged_obj_1} into the {base_obj}."
        assets = [
            AssetRecord("dragged_obj_1", "object", [V], View(RGB, segm(v_box))),
            AssetRecord("base_obj", "object", [BOWL], View(RGB, segm(bowl_box))),
        ]
    turn = yaw_quaternion(math.radians(-60.4)) if end_effector == "suction" else (0.0, 0.0, 0.0, 1.0)
    actions = [
        Action((0.5, 0.0), (0.6, 0.2), pose1_rotation=turn, obj_id=5),
        Action((0.4, -0.1), (0.7, 0.3), obj_id=5),
    ]
    frames = [View(RGB, segm(v_box, bowl_box)) for _ in range(3)]
    return EpisodeRecord(
        "visual_manipulation-train-0000007",
        "visual_manipulation",
        "train",
        7,
        prompt,
        end_effector,
        [V, BOWL],
        actions,
        assets,
        frames,
    )


def test_box_arithmetic_and_pixel_mapping_follow_llara():
    assert box_text(box_numbers((118, 64, 138, 88))) == "<b>(0.500, 0.594), {0.078, 0.188}</b>"
    assert box_numbers((117, 64, 138, 89)) == (127 / 256, 76 / 128, 21 / 256, 25 / 128)  # floor, no +1
    assert tuple(f"{v:.3f}" for v in position_to_image(0.5, 0.0)) == ("0.500", "0.609")
    x, y = image_to_position(0.5, 0.609)
    assert abs(x - 0.5) < 0.006 and abs(y - 0.0) < 0.005
    assert image_to_position(-1.0, 2.0) == (0.75, -0.5)  # clipped to the workspace


def test_d_inbc_sample_word_for_word():
    samples = list(main_samples(synthetic_episode(), "d-inbc", ExactDetector()))
    assert [s.id for s in samples] == [
        "visual_manipulation-train-0000007_0",
        "visual_manipulation-train-0000007_1",
    ]
    task = (
        "<image0>\n<task>Put the <p>red and purple stripe letter V</p> at <b>(0.500, 0.594), {0.078, "
        "0.188}</b> into the <p>wooden bowl</p> at <b>(0.273, 0.391), {0.156, "
        "0.156}</b>.</task>\n" + SUCTION_FORMAT
    )
    act1 = (
        "Pick up the <p>red and purple stripe letter V</p> at <b>(0.500, 0.609)</b>, rotate <r>[60]</r> "
        "degrees, and drop it at <b>(0.695, 0.750)</b>."
    )
    act2 = (
        "Pick up the <p>red and purple stripe letter V</p> at <b>(0.402, 0.469)</b>, rotate <r>[0]</r> "
        "degrees, and drop it at <b>(0.793, 0.891)</b>."
    )
    assert samples[0].human == task
    assert samples[0].answer == f"Step 1: {act1}\nStep 2: {act2}"
    assert samples[1].human == task + (
        "\nYou have finished: Step 1: Pick up the object at <b>(0.500, 0.609)</b>, "
        "rotate <r>[60]</r> degrees, and drop it at <b>(0.695, 0.750)</b>."
    )
    assert samples[1].answer == f"Step 2: {act2}"
    assert [(im.path, im.role) for im in samples[1].images] == [
        ("visual_manipulation-train-0000007/rgb_front/1.jpg", "current")
    ]
    single = list(main_samples(synthetic_episode(), "d-inbc", ExactDetector(), answer="single"))
    assert single[0].answer == f"Step 1: {act1}"


def test_inbc_and_scene_placeholders_and_sweeps():
    ep = synthetic_episode()
    inbc = next(main_samples(ep, "inbc", ExactDetector()))
    assert inbc.human.startswith(
        "<image0>\n<task>Put the <p>red and purple stripe letter V</p> into the "
        "<p>wooden bowl</p>.</task>\nEvery action"
    )
    scene_ep = synthetic_episode(scene=True)
    assert next(main_samples(scene_ep, "inbc", ExactDetector())).human.startswith(
        "<image0>\n<task>Rearrange to this scene then restore.</task>\n"
    )
    d = next(main_samples(scene_ep, "d-inbc", ExactDetector()))
    assert d.human.startswith(
        "<image0>\n<task>Rearrange to this <scene><p>red and purple stripe letter V</p> at <b>(0.500, "
        "0.594), {0.078, 0.188}</b>.\n<p>wooden bowl</p> at <b>(0.273, 0.391), {0.156, 0.156}</b>.</scene> "
        "then restore.</task>\n"
    )
    sweep = next(main_samples(synthetic_episode("spatula"), "d-inbc", ExactDetector()))
    assert sweep.human.endswith(SPATULA_FORMAT)
    assert sweep.answer.startswith(
        "Step 1: Sweep the <p>red and purple stripe letter V</p> at <b>(0.500, 0.609)</b>"
        ", rotate <r>[0]</r> degrees, and stop at <b>(0.695, 0.750)</b>.\n"
    )


def test_litevlp_m_collects_or_interleaves_its_images():
    ep = synthetic_episode(scene=True)
    samples = list(main_samples(ep, "litevlp-m", ExactDetector(), max_history=1))
    last = samples[1]
    assert [im.role for im in last.images] == ["goal", "history", "current"]
    assert [im.path.split("/", 1)[1] for im in last.images] == [
        "rgb_front/a_scene.png",
        "rgb_front/0.jpg",
        "rgb_front/1.jpg",
    ]
    assert last.human.startswith("<image0>\n<image1>\n<image2>\n<task>Rearrange to this <scene>")
    assert "\nObservation before step 1: <scene><p>" in last.human
    assert "\nCurrent observation: <scene><p>" in last.human
    inter = list(main_samples(ep, "litevlp-m", ExactDetector(), image_order="interleaved", max_history=1))[1]
    assert inter.human.startswith("<task>Rearrange to this <image0>\n<scene>")
    assert "\nObservation before step 1: <image1>\n<scene>" in inter.human
    assert "\nCurrent observation: <image2>\n<scene>" in inter.human
    no_history = list(main_samples(ep, "litevlp-m", ExactDetector(), max_history=0))[1]
    assert [im.role for im in no_history.images] == ["goal", "current"]


def test_parser_reads_answers_back_with_the_clockwise_sign():
    ep = synthetic_episode()
    answer = next(main_samples(ep, "d-inbc", ExactDetector())).answer
    steps = parse_answer(answer)
    assert [s.rotation for s in steps] == [60.0, 0.0]
    actions = answer_actions(answer)
    assert math.degrees(quaternion_yaw(actions[0].pose1_rotation)) == pytest.approx(-60.0)
    assert actions[0].pose0_rotation == (0.0, 0.0, 0.0, 1.0)
    for got, want in zip(actions, ep.actions):
        assert np.allclose(got.pose0_position, want.pose0_position, atol=0.007)
        assert np.allclose(got.pose1_position, want.pose1_position, atol=0.007)
    with pytest.raises(AnswerError, match="no action"):
        parse_answer("I would rather not.")
    with pytest.raises(AnswerError, match="rotation"):
        parse_answer("Pick up at <b>(0.1, 0.2)</b>, rotate <r>[]</r>, drop at <b>(0.3, 0.4)</b>.")
    with pytest.raises(AnswerError, match="not two numbers"):
        parse_answer("Pick up at <b>(a, b)</b>, rotate <r>[5]</r>, drop at <b>(0.3, 0.4)</b>.")
    # only the first step matters to a single-step policy
    assert first_action(
        "Step 1: at <b>(0.5, 0.609)</b> <r>[0]</r> to <b>(0.5, 0.7)</b>\nStep 2: (x, y) [-]"
    ).pose0_position == image_to_position(0.5, 0.609)


def test_aux_sets_follow_llara():
    ep = synthetic_episode()
    sets = aux_samples(
        ep, ("obj_det", "obj_loc", "act_pred", "fut_pred", "spa_rel", "tmp_rel"), ExactDetector()
    )
    assert len(sets["obj_det"]) == 3 + 2  # every observation and every prompt asset
    assert len(sets["obj_loc"]) == 3 * 2 + 2
    assert len(sets["act_pred"]) == len(sets["fut_pred"]) == 2
    assert len(sets["spa_rel"]) == 3 * 2 + 0 and len(sets["tmp_rel"]) == 2 * 2
    det = sets["obj_det"][0]
    assert det.id == "obj_det/visual_manipulation-train-0000007/rgb_front/0.jpg"
    assert det.answer == (
        "<scene><p>red and purple stripe letter V</p> at <b>(0.500, 0.594), {0.078, 0.188}</b>.\n"
        "<p>wooden bowl</p> at <b>(0.273, 0.391), {0.156, 0.156}</b>.</scene>"
    )
    assert det.human.startswith("<image>\n")
    assert (
        sets["obj_loc"][0].answer
        == "<p>red and purple stripe letter V</p> at <b>(0.500, 0.594), {0.078, 0.188}</b>."
    )
    act = sets["act_pred"][0]
    assert act.human.endswith("\n" + SUCTION_FORMAT) and act.answer.startswith(
        "Pick up the <p>red and purple"
    )
    assert (
        "pick up the <p>red and purple stripe letter V</p> at <b>(0.500, 0.609)</b>, rotate <r>[60]</r> "
        "degrees, and drop it at <b>(0.695, 0.750)</b>, what will" in sets["fut_pred"][0].human
    )
    spa = sets["spa_rel"][0]
    assert spa.answer == (
        "<p>red and purple stripe letter V</p> is right and bottom from <p>wooden bowl</p> with 2d "
        "center distance (x,y) of <d>(0.227, 0.203)</d> and euclidean center distance of "
        "<e>0.304</e>."
    )
    tmp = sets["tmp_rel"][0]
    assert tmp.human.startswith("<image>/n") and tmp.answer.startswith(
        "The distance between <p>wooden bowl</p> and <p>red and purple stripe letter V</p> does not change. "
        "2d"
    )
    again = aux_samples(ep, ("obj_det",), ExactDetector(), seed=0)["obj_det"]
    assert [s.human for s in again] == [s.human for s in sets["obj_det"]]  # seeded template draws


def test_scene_loc_asks_a_box_the_current_observation_s_text_gives_as_a_litevlp_m_request_writes_it():
    """scene_loc: text only, one sample per observation; the observations so far as litevlp-m writes them, and the
    answer is the asked object's line of the current scene."""
    ep = synthetic_episode()
    samples = aux_samples(ep, ("scene_loc",), ExactDetector())["scene_loc"]
    assert [s.step for s in samples] == [0, 1, 2] and all(s.images == [] for s in samples)
    assert [s.id for s in samples] == [f"scene_loc/{ep.key}/{t}" for t in range(3)]
    first, last = samples[0], samples[2]
    assert first.human.startswith("Current observation: <scene>") and "Observation before" not in first.human
    before, current = last.human.split("\nCurrent observation: ")
    assert before.startswith("Observation before step 1: <scene>") and "\nObservation before step 2: <scene>" in before
    assert last.answer.endswith("</b>.") and "\n" + last.answer in "\n" + current.split("</scene>")[0][7:] + "\n"
    name = last.answer.split(" at <b>")[0]
    assert current.endswith(f"Where is {name} in the current observation? Answer with its box in the format "
                            "<b>(x, y), {w, h}</b>.")
    # The same lines as the litevlp-m request of the same step writes for its current observation.
    request = next(s for s in main_samples(ep, "litevlp-m", ExactDetector()) if s.step == 1)
    assert samples[1].human.split("\nWhere is")[0] in request.human
    again = aux_samples(ep, ("scene_loc",), ExactDetector(), seed=0)["scene_loc"]
    assert [(s.human, s.answer) for s in again] == [(s.human, s.answer) for s in samples]  # seeded draws


@pytest.fixture(scope="module")
def converted(small_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("conv") / "d-inbc"
    meta = convert_dataset(small_dataset, out, ConvertOptions("d-inbc"), workers=2)
    return out, meta


def recorded_actions(dataset) -> int:
    return sum(
        pq.ParquetFile(s)
        .read(columns=["actions"])
        .column("actions")
        .combine_chunks()
        .value_lengths()
        .to_numpy()
        .sum()
        for s in sorted(Path(dataset).glob("*.parquet"))
    )


def test_d_inbc_has_one_sample_per_recorded_action(small_dataset, converted):
    out, meta = converted
    assert meta["kind"] == "conversations" and meta["complete"] and meta["format"] == "d-inbc"
    assert meta["samples"] == meta["sets"]["d-inbc"] == recorded_actions(small_dataset)
    assert meta["episodes"] == 8
    assert validate_converted(out) == []


def test_conversion_loads_with_datasets_features(converted):
    from datasets import load_dataset

    out, meta = converted
    ds = load_dataset("parquet", data_files=sorted(str(p) for p in out.glob("*.parquet")), split="train")
    row = ds[0]
    assert row["images"][0].size == (256, 128)
    assert row["conversations"][0]["from"] == "human" and row["conversations"][0]["value"].startswith(
        "<image0>\n"
    )
    assert row["image_roles"] == ["current"] and len(ds) == meta["samples"]


def test_round_trip_replays_the_episodes(small_dataset, converted, world):
    """Answers parsed back into actions lose only LLaRA's rounding (within one pixel, one degree), and
    replayed they succeed in >= 97 % of episodes. An episode whose oracle picked an object at the very edge of
    its top surface can lose its grip to that rounding (the parsed pick lands on another body than the
    recorded pick): such episodes are the oracle's missing margin, counted apart (see benchmarks/convert.py
    --roundtrip)."""
    import warnings

    from converters.replay import read_answers, replay_answers

    out, _ = converted
    answers = read_answers(out)
    recorded = {}
    for shard in sorted(Path(small_dataset).glob("*.parquet")):
        for r in (
            pq.ParquetFile(shard)
            .read(columns=["episode_id", "task", "partition", "seed", "actions"])
            .to_pylist()
        ):
            recorded[r["episode_id"]] = r
    successes, edge_picks = 0, []
    for key, row in recorded.items():
        steps = answers[key]
        assert sorted(steps) == list(range(len(row["actions"])))
        for i, a in enumerate(row["actions"]):
            parsed = first_action(steps[i])
            assert np.allclose(parsed.pose0_position, a["pose0_position"], atol=1.01 / 178)
            assert np.allclose(parsed.pose1_position, a["pose1_position"], atol=1.01 / 178)
            assert abs(math.degrees(parsed.delta_yaw - quaternion_yaw(a["pose1_rotation"]))) < 1.0 + 1e-6
        replay = replay_answers(world, row, steps)
        if replay.edge_pick:
            edge_picks.append(key)
        successes += replay.success
    if edge_picks:
        warnings.warn(f"oracle picks at an object's edge lost to rounding in {edge_picks}")
    assert len(edge_picks) <= len(recorded) // 4
    assert successes / (len(recorded) - len(edge_picks)) >= 0.97


def test_conversions_are_deterministic_whatever_the_workers(small_dataset, tmp_path):
    one = convert_dataset(small_dataset, tmp_path / "a", ConvertOptions("aux-d"), workers=1)
    two = convert_dataset(small_dataset, tmp_path / "b", ConvertOptions("aux-d"), workers=2)
    assert one["sets"] == two["sets"] and set(one["sets"]) == {
        "obj_det",
        "obj_loc",
        "act_pred",
        "fut_pred",
        "spa_rel",
        "tmp_rel",
    }
    for name in one["shards"]:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    assert validate_converted(tmp_path / "a") == []


def test_mix_keeps_each_aux_set_at_most_as_large_as_the_main_set(small_dataset, tmp_path):
    meta = convert_dataset(small_dataset, tmp_path / "m", ConvertOptions("aux-b", mix=True), workers=1)
    n = meta["sets"]["d-inbc"]
    assert set(meta["sets"]) == {"d-inbc", "obj_det", "obj_loc", "act_pred", "fut_pred"}
    assert all(meta["sets"][s] <= n for s in ("obj_det", "obj_loc", "act_pred", "fut_pred"))
    assert meta["sets"]["obj_loc"] == n  # obj_loc has more samples than actions everywhere


def test_cli_convert_errors_are_one_line_with_exit_2(small_dataset, tmp_path):
    runner = CliRunner()
    cases = [
        (
            ["convert", str(small_dataset), "--format", "x-inbc", "--out", str(tmp_path / "o")],
            "unknown format",
        ),
        (
            ["convert", str(tmp_path / "none"), "--format", "d-inbc", "--out", str(tmp_path / "o")],
            "does not exist",
        ),
        (
            [
                "convert",
                str(small_dataset),
                "--format",
                "d-inbc",
                "--image-order",
                "interleaved",
                "--out",
                str(tmp_path / "o"),
            ],
            "litevlp-m only",
        ),
    ]
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "x-train-00000.parquet").write_bytes(b"not parquet")
    cases.append(
        (["convert", str(bad), "--format", "d-inbc", "--out", str(tmp_path / "o")], "not a readable")
    )
    for args, message in cases:
        result = runner.invoke(app, args)
        assert result.exit_code == 2, result.output
        assert message in result.output and result.output.strip().count("\n") <= 1, result.output
    out = tmp_path / "conv"
    assert (
        runner.invoke(app, ["convert", str(small_dataset), "--format", "inbc", "--out", str(out)]).exit_code
        == 0
    )
    again = runner.invoke(app, ["convert", str(small_dataset), "--format", "inbc", "--out", str(out)])
    assert again.exit_code == 0  # same options: nothing left to do
    other = runner.invoke(app, ["convert", str(small_dataset), "--format", "d-inbc", "--out", str(out)])
    assert other.exit_code == 2 and "other options" in other.output


def test_resume_converts_only_missing_shards_and_leaves_no_partial_files(small_dataset, tmp_path):
    out = tmp_path / "r"
    meta = convert_dataset(small_dataset, out, ConvertOptions("d-inbc"), workers=1)
    first = out / meta["shards"][0]
    before = first.read_bytes()
    (out / meta["shards"][1]).unlink()
    again = convert_dataset(small_dataset, out, ConvertOptions("d-inbc"), workers=1)
    assert again["samples"] == meta["samples"] and first.read_bytes() == before
    assert not [p for p in out.iterdir() if ".tmp-" in p.name]


def test_text_only_samples_are_exported_without_images(small_dataset, tmp_path):
    """scene_loc's samples have no image: LLaVA's loader stacks the images a sample lists (an empty list fails) and
    InternVL reads a sample without one as pure text, so both exports leave the image fields out, as their own text
    samples are written (image samples keep theirs: test_exports_llara_internvl_and_vima). scene-loc is not one of
    LLaRA's sets, so its conversion refuses LLaRA's --mix."""
    conv = tmp_path / "scene-loc"
    meta = convert_dataset(small_dataset, conv, ConvertOptions("scene-loc"), workers=1)
    runner = CliRunner()
    for target in ("llara", "internvl"):
        result = runner.invoke(app, ["export", str(conv), "--format", target, "--out", str(tmp_path / target)])
        assert result.exit_code == 0, result.output
    llara = json.loads((tmp_path / "llara" / "scene-loc.json").read_text())
    internvl = [json.loads(x) for x in (tmp_path / "internvl" / "vimagen_scene-loc.jsonl").read_text().splitlines()]
    assert len(llara) == len(internvl) == meta["samples"] > 0
    assert all(set(e) == {"id", "conversations"} and e["id"].startswith("scene_loc/") for e in llara + internvl)
    assert "<image" not in json.dumps(llara + internvl)
    assert not (tmp_path / "internvl" / "images").exists() or not any((tmp_path / "internvl" / "images").iterdir())
    with pytest.raises(ConvertError, match="--mix is LLaRA's D-inBC mix and applies to its auxiliary formats"):
        ConvertOptions("scene-loc", mix=True).resolved()


def test_exports_llara_internvl_and_vima(small_dataset, converted, tmp_path):
    runner = CliRunner()
    out, meta = converted
    result = runner.invoke(app, ["export", str(out), "--format", "llara", "--out", str(tmp_path / "llara")])
    assert result.exit_code == 0, result.output
    data = json.loads((tmp_path / "llara" / "d-inbc.json").read_text())
    assert len(data) == meta["samples"]
    assert set(data[0]) == {"id", "image", "conversations"}
    image = tmp_path / "llara" / data[0]["image"][0]
    assert image.name.endswith(".jpg") and cv2.imread(str(image)).shape == (128, 256, 3)

    result = runner.invoke(app, ["export", str(out), "--format", "internvl", "--out", str(tmp_path / "ivl")])
    assert result.exit_code == 0, result.output
    ivl_meta = json.loads((tmp_path / "ivl" / "internvl_meta.json").read_text())
    entry = ivl_meta["vimagen_d-inbc"]
    assert entry["length"] == meta["samples"] and entry["repeat_time"] == 1
    lines = [json.loads(x) for x in (tmp_path / "ivl" / entry["annotation"]).read_text().splitlines()]
    first = lines[0]
    assert first["conversations"][0]["value"].startswith("<image>\n<task>") and "<image0>" not in json.dumps(
        first
    )
    assert (tmp_path / "ivl" / entry["root"] / first["image"]).exists()

    result = runner.invoke(
        app, ["export", str(small_dataset), "--format", "vima", "--layout", "folders", "--out", str(tmp_path / "vima")]
    )
    assert result.exit_code == 0, result.output
    folder = tmp_path / "vima" / "rotate" / "000000"
    obs = pickle.loads((folder / "obs.pkl").read_bytes())
    actions = pickle.loads((folder / "action.pkl").read_bytes())
    traj = pickle.loads((folder / "trajectory.pkl").read_bytes())
    steps = traj["steps"]
    assert obs["segm"]["front"].shape == (steps + 1, 128, 256) and obs["segm"]["top"].dtype == np.uint8
    assert list(obs["ee"]) == [0] * (steps + 1)
    assert actions["pose1_rotation"].shape == (steps, 4) and actions["pose0_position"].dtype == np.float32
    assert {
        "prompt",
        "prompt_assets",
        "steps",
        "success",
        "failure",
        "obj_id_to_info",
        "end_effector_type",
    } <= set(traj)
    asset = traj["prompt_assets"]["dragged_obj"]
    assert asset["rgb"]["front"].shape == (3, 128, 256) and asset["placeholder_type"] == "object"
    assert set(asset["segm"]["obj_info"]) == {"obj_id", "obj_name", "obj_color"}
    assert len(list((folder / "rgb_top").glob("*.jpg"))) == steps + 1
    assert (tmp_path / "vima" / "rotate" / "metadata.pkl").exists()
    taken = runner.invoke(
        app, ["export", str(small_dataset), "--format", "vima", "--out", str(tmp_path / "vima")]
    )
    assert taken.exit_code == 2 and "already exists" in taken.output


def test_validate_reports_a_broken_answer(converted, tmp_path):
    import pyarrow as pa

    out, meta = converted
    broken = tmp_path / "broken"
    broken.mkdir()
    copied = json.loads((out / "meta.json").read_text())
    del copied["outputs"]  # the shards are rewritten below: their recorded sizes and hashes no longer apply
    (broken / "meta.json").write_text(json.dumps(copied))
    for name in meta["shards"]:
        table = pq.read_table(out / name)
        rows = table.to_pylist()
        if name == meta["shards"][0]:
            rows[0]["conversations"][1]["value"] = "Step 1: Pick up the thing somewhere."
        pq.write_table(pa.Table.from_pylist(rows, schema=table.schema), broken / name)
    problems = validate_converted(broken)
    assert len(problems) == 1 and "no action in the answer" in problems[0]
    assert validate_converted(tmp_path) == [f"{tmp_path} has no meta.json with kind 'conversations'"]


def test_the_pool_module_is_light_so_the_forkserver_starts_before_the_converters_import():
    """`vimagen convert` starts its forkserver from converters.pool before importing the converters, so that
    the forkserver's imports run beside the command's own: the module must not import them (or datasets)."""
    code = ("import sys, converters.pool; heavy = [m for m in ('converters.convert', 'datasets', 'pyarrow', 'cv2') "
            "if m in sys.modules]; print(heavy); sys.exit(bool(heavy))")
    result = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr
