"""Grounding supervision: obj_det boxes -> one class per image token, the auxiliary loss in training, and a
checkpoint that keeps its head."""

import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from typer.testing import CliRunner

from converters.convert import ConvertOptions, convert_dataset
from litevlp_train.arguments import parse
from litevlp_train.cli import app
from litevlp_train.constants import IGNORE_INDEX
from litevlp_train.data import ChatEncoder, Collator, ConversationDataset, DataError, load_sets
from litevlp_train.grounding import BACKGROUND, Box, BoxIndex, sample_targets, split_name, token_targets
from litevlp_train.model import load_model
from litevlp_train.train import train


def test_each_object_names_the_token_that_holds_its_centre():
    base, block = Box("blue square", 0.30, 0.70, 0.30, 0.40), Box("red block", 0.33, 0.66, 0.08, 0.15)
    far = Box("green heart", 0.95, 0.10, 0.08, 0.15)
    got = token_targets([(base, (1, 1)), (block, (2, 2)), (far, (3, 3))], grid=4)
    assert got[2 * 4 + 1] == (2, 2)  # block and base share cell (row 2, col 1): the smaller box names it
    assert got[0 * 4 + 3] == (3, 3)
    assert sum(c != (BACKGROUND, BACKGROUND) for c in got) == 2 and len(got) == 16


def test_names_split_into_texture_and_shape():
    assert split_name("yellow paisley L-shaped block") == ("yellow paisley", "L-shaped block")
    assert split_name("red and blue polka dot letter G") == ("red and blue polka dot", "letter G")
    assert split_name("plastic shorter block") == ("plastic", "shorter block")
    assert split_name("green block") == ("green", "block")


def test_the_index_reads_obj_det_answers_and_skips_prompt_assets():
    answer = ("<scene><p>blue square</p> at <b>(0.344, 0.742), {0.305, 0.430}</b>.\n"
              "<p>yellow paisley triangle</p> at <b>(0.930, 0.773), {0.090, 0.172}</b>.</scene>")
    rows = [{"set": "obj_det", "episode": "e", "step": 0, "conversations": [{"from": "human", "value": "?"},
                                                                          {"from": "gpt", "value": answer}]},
            {"set": "obj_det", "episode": "e", "step": -1, "conversations": [{"from": "gpt", "value": answer}]},
            {"set": "obj_loc", "episode": "e", "step": 1, "conversations": [{"from": "gpt", "value": answer}]}]
    index = BoxIndex.from_rows(rows)
    assert list(index.frames) == [("e", 0)]
    assert index.textures == ["blue", "yellow paisley"] and index.shapes == ["square", "triangle"]
    targets = sample_targets(index, "e", 0, ["prompt_asset", "current"], [1, 1], 16)
    assert targets[:16] == [(IGNORE_INDEX, IGNORE_INDEX)] * 16  # the prompt asset is not the described frame
    assert targets[16 + 2 * 4 + 1] == (1, 1) and targets[16 + 3 * 4 + 3] == (2, 2)
    assert sample_targets(index, "e", 5, ["current"], [1], 16) is None  # a frame nobody described


@pytest.fixture(scope="module")
def aux(small_dataset, tmp_path_factory):
    root = tmp_path_factory.mktemp("grounding")
    convert_dataset(small_dataset, root / "aux-b", ConvertOptions("aux-b"), workers=1)
    convert_dataset(small_dataset, root / "d-inbc", ConvertOptions("d-inbc"), workers=1)
    model = root / "model"
    result = CliRunner().invoke(app, ["make-model", str(model), "--hidden", "32", "--layers", "1", "--heads", "2",
                                      "--image-size", "56", "--vocab-from", str(root / "d-inbc")])
    assert result.exit_code == 0, result.output
    return root


def test_training_with_grounding_logs_its_loss_and_saves_the_head(aux, tmp_path):
    torch.set_num_threads(1)
    out = tmp_path / "run"
    argv = ["--model", str(aux / "model"), "--data", str(aux / "d-inbc"), str(aux / "aux-b"),
            "--output_dir", str(out), "--moc", "False", "--freeze_vision", "False", "--max_steps", "3",
            "--per_device_train_batch_size", "4", "--logging_steps", "1", "--save_steps", "100", "--use_cpu", "True",
            "--sets", "d-inbc", "obj_loc", "--grounding_weight", "0.5"]
    train(*parse(argv))
    history = json.loads((out / "trainer_state.json").read_text())["log_history"]
    assert any(h.get("grounding_loss", 0) > 0 for h in history)
    config = json.loads((out / "config.json").read_text())
    assert config["grounding_weight"] == 0.5
    model = load_model(out)
    classes = len(config["grounding_textures"]) + len(config["grounding_shapes"]) + 2
    assert model.grounding_head is not None and model.grounding_head.out_features == classes

    # d-inbc's current frame is described by obj_det: its tokens carry targets through the collator
    encoder = ChatEncoder.from_pretrained(aux / "model")
    rows = load_sets([aux / "d-inbc", aux / "aux-b"])
    index = BoxIndex.from_rows(rows)
    view = ConversationDataset(rows.filter(lambda s: s == "d-inbc", input_columns="set"), encoder, index)
    sample = view[0]
    assert sample.grounding is not None and len(sample.grounding) == encoder.image_seq_length
    batch = Collator(encoder.tokenizer.pad_token_id, encoder.context_id, 28, model_moc_off(), 4)([sample, view[1]])
    assert tuple(batch["grounding_labels"].shape) == (2 * encoder.image_seq_length, 2)


def model_moc_off():
    from litevlp_train.moc import MOCConfig

    return MOCConfig(False)


def test_grounding_without_obj_det_rows_is_refused(aux, tmp_path):
    argv = ["--model", str(aux / "model"), "--data", str(aux / "d-inbc"), "--output_dir", str(tmp_path / "r"),
            "--max_steps", "1", "--use_cpu", "True", "--grounding_weight", "1"]
    with pytest.raises(DataError, match="needs obj_det rows"):
        train(*parse(argv))
    assert not (tmp_path / "r" / "model.safetensors").exists()


def test_a_token_per_patch_model_trains_with_grounding(aux, tmp_path):
    """--downsample-ratio 1.0: no pixel shuffle, so a 56-px tile gives 4x4 tokens (not 2x2), each one ViT patch."""
    torch.set_num_threads(1)
    model = tmp_path / "model"
    result = CliRunner().invoke(app, ["make-model", str(model), "--hidden", "32", "--layers", "1", "--heads", "2",
                                      "--image-size", "56", "--downsample-ratio", "1.0", "--tokenizer", "words",
                                      "--vocab-from", str(aux / "d-inbc")])
    assert result.exit_code == 0, result.output
    config = json.loads((model / "config.json").read_text())
    assert config["image_seq_length"] == 16 and config["downsample_ratio"] == 1.0
    out = tmp_path / "run"
    train(*parse(["--model", str(model), "--data", str(aux / "d-inbc"), str(aux / "aux-b"), "--output_dir", str(out),
                  "--moc", "False", "--freeze_vision", "False", "--max_steps", "2", "--per_device_train_batch_size",
                  "2", "--logging_steps", "1", "--save_steps", "100", "--use_cpu", "True", "--sets", "d-inbc",
                  "obj_loc", "--grounding_weight", "1"]))
    history = json.loads((out / "trainer_state.json").read_text())["log_history"]
    assert any(h.get("grounding_loss", 0) > 0 for h in history)
    bad = CliRunner().invoke(app, ["make-model", str(tmp_path / "x"), "--downsample-ratio", "0.25"])
    assert bad.exit_code != 0 and "--downsample-ratio must be 0.5" in bad.output


def test_lora_trains_the_grounding_head_merges_without_it_and_refuses_an_unfrozen_vit(aux, tmp_path):
    pytest.importorskip("peft")
    from safetensors.torch import load_file

    from litevlp_train.train import build

    out = tmp_path / "lora"
    argv = ["--model", str(aux / "model"), "--data", str(aux / "d-inbc"), str(aux / "aux-b"), "--output_dir",
            str(out), "--moc", "False", "--max_steps", "2", "--per_device_train_batch_size", "4", "--save_steps",
            "100", "--use_cpu", "True", "--sets", "d-inbc", "obj_loc", "--grounding_weight", "1", "--lora_r", "4",
            "--learning_rate", "1e-2", "--report_to", "none"]
    model = build(*parse(argv))[0]
    trainable = [n for n, p in model.named_parameters() if p.requires_grad]
    assert any("grounding_head.modules_to_save" in n for n in trainable), trainable
    init = {n.rsplit(".", 1)[-1]: p.detach().clone() for n, p in model.named_parameters()
            if "grounding_head.modules_to_save" in n}  # weight, bias
    train(*parse(argv))
    adapter = load_file(out / "adapter_model.safetensors")
    heads = {k: v for k, v in adapter.items() if "grounding_head" in k}
    assert heads and any(not torch.equal(v, init[k.rsplit(".", 1)[-1]]) for k, v in heads.items())  # it trained
    merged = CliRunner().invoke(app, ["merge", str(out), str(tmp_path / "merged")])
    assert merged.exit_code == 0, merged.output
    assert load_model(tmp_path / "merged").grounding_head is None  # training-only: left out of the merged model

    refused = CliRunner().invoke(app, ["train", "--data", str(aux / "d-inbc"), "--model", str(aux / "model"),
                                       "--out", str(tmp_path / "r"), "--lora-r", "4", "--freeze_vision", "False"])
    assert refused.exit_code == 2 and "--freeze_vision False" in refused.output
    assert len(refused.output.strip().splitlines()) == 1 and not (tmp_path / "r").exists()
