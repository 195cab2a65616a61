"""The served model is the trained model: export-serving's processor tiles as training did, its logits equal the
litevlp: policy's, a MOC-trained checkpoint is refused, truncated weights are one line, `--eval_every` under
torchrun."""

import json
import os
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytestmark = pytest.mark.usefixtures("one_thread")

from typer.testing import CliRunner

from litevlp_train.cli import app

# What docs/training.md tells vLLM for a model trained with one tile per image (--max_tiles 1).
VLLM_MM_PROCESSOR_KWARGS = {"crop_to_patches": False, "min_patches": 1, "max_patches": 1}


@pytest.fixture(scope="module")
def no_moc_run(tiny, litevlp_m, hf_cache, tmp_path_factory):
    """A --no-moc run of two steps on the tiny model (its record says MOC off, one tile, 112-pixel tiles)."""
    from litevlp_train.arguments import parse
    from litevlp_train.train import train

    out = tmp_path_factory.mktemp("runs") / "no-moc"
    train(*parse(["--model", str(tiny), "--data", str(litevlp_m), "--output_dir", str(out), "--moc", "False",
                  "--max_samples", "4", "--per_device_train_batch_size", "2", "--max_steps", "2",
                  "--cache_dir", hf_cache, "--use_cpu", "True", "--save_steps", "1000", "--report_to", "none"]))
    return out


@pytest.fixture(scope="module")
def export(no_moc_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("served") / "export"
    result = CliRunner().invoke(app, ["export-serving", str(no_moc_run), str(out)])
    assert result.exit_code == 0, result.output
    assert "crop_to_patches" in result.output  # the vLLM flag is printed
    return out


def request(litevlp_m, hf_cache):
    """The multi-image sample with the most images: (human, images as arrays, roles)."""
    from litevlp_train.data import decode_images, load_sets, row_turns

    rows = load_sets([litevlp_m], cache_dir=hf_cache)
    i = max(range(len(rows)), key=lambda k: len(rows[k]["images"]))
    human, _ = row_turns(rows[i])
    return human, [np.asarray(im) for im in decode_images(rows[i]["images"])], rows[i]["image_roles"]


def test_record_holds_moc_tiles_and_image_size(no_moc_run):
    from litevlp_train.trained_on import TrainedOn

    record = TrainedOn.read(no_moc_run)
    assert (record.moc, record.max_tiles, record.image_size, record.moc_scope) == (False, 1, 112, "all")
    assert record.moc_config().enabled is False


def test_processor_of_the_export_tiles_as_trained(export, no_moc_run):
    from PIL import Image

    from litevlp_train.served import load_processor, user_message

    processor = load_processor(export)
    assert type(processor).__name__ == "InternVLProcessor"
    seq = processor.image_seq_length
    frame = Image.fromarray(np.random.default_rng(0).integers(0, 255, (128, 256, 3), dtype=np.uint8))
    messages, images = user_message("look: <image0>\nnow", [frame])
    text = processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
    for kwargs in ({}, VLLM_MM_PROCESSOR_KWARGS):  # the export alone, and with the documented vLLM kwargs
        batch = processor(text=text, images=images, return_tensors="pt", **kwargs)
        assert batch["pixel_values"].shape[0] == 1, kwargs  # one tile, as trained (--max_tiles 1)
        assert int((batch["input_ids"] == processor.image_token_id).sum()) == seq == 16
    assert json.loads((export / "serving.json").read_text())["mm_processor_kwargs"] == VLLM_MM_PROCESSOR_KWARGS
    # The checkpoint as training wrote it: the processor's own default (crop_to_patches) cuts the frame up.
    plain = load_processor(no_moc_run)(text=text, images=images, return_tensors="pt")
    assert plain["pixel_values"].shape[0] > 1


def test_transformers_policy_on_the_export_has_the_logits_of_the_litevlp_policy(export, no_moc_run, litevlp_m,
                                                                                hf_cache):
    from litevlp_train.policy import LiteVLPPolicy
    from litevlp_train.served import TransformersPolicy

    human, images, roles = request(litevlp_m, hf_cache)
    assert len(images) > 2
    ours = LiteVLPPolicy(no_moc_run, max_new_tokens=24, device="cpu")
    assert ours.collator.moc.enabled is False  # from the record: a --no-moc model is evaluated without MOC
    served = TransformersPolicy(export, max_new_tokens=24, device="cpu")
    assert type(served.model).__name__ == "InternVLForConditionalGeneration"
    mine, theirs = ours.inputs(human, images, roles), served.inputs(human, images)
    assert torch.equal(mine["input_ids"], theirs["input_ids"])  # the served prompt is the trained one
    with torch.no_grad():
        a = ours.model(**mine).logits
        b = served.model(**theirs).logits
    torch.testing.assert_close(a, b)
    assert ours.answer(human, images, roles) == served.answer(human, images)


def test_export_refuses_a_moc_trained_checkpoint_unless_told_to_drop_moc(no_moc_run, tmp_path):
    moc_run = tmp_path / "moc-run"
    shutil.copytree(no_moc_run, moc_run, ignore=shutil.ignore_patterns("checkpoint-*", "runs"))
    config = json.loads((moc_run / "config.json").read_text())
    config["vimagen_trained_on"]["moc"] = True
    (moc_run / "config.json").write_text(json.dumps(config))
    refused = CliRunner().invoke(app, ["export-serving", str(moc_run), str(tmp_path / "out")])
    assert refused.exit_code == 2 and "MOC" in refused.output and "--drop-moc" in refused.output
    assert len(refused.output.strip().splitlines()) == 1 and not (tmp_path / "out").exists()
    dropped = CliRunner().invoke(app, ["export-serving", str(moc_run), str(tmp_path / "out"), "--drop-moc"])
    assert dropped.exit_code == 0, dropped.output
    assert json.loads((tmp_path / "out" / "serving.json").read_text())["moc_dropped"] is True


def env():
    return {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p), "OMP_NUM_THREADS": "1"}


def truncated(export, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(export, broken)
    weights = broken / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    return broken


EVAL = ["eval", "--tasks", "rotate", "--partitions", "L1", "--episodes", "1", "--out"]


def test_truncated_weights_are_one_line_in_vimagen_eval(export, tmp_path):
    broken = truncated(export, tmp_path)
    run = subprocess.run([sys.executable, "-m", "vimagen", *EVAL, str(tmp_path / "eval"), "--policy",
                          f"litevlp:{broken}"], env=env(), capture_output=True, text=True, timeout=300, check=False)
    said = run.stderr.strip().splitlines()
    assert run.returncode != 0 and len(said) == 1, run.stderr
    assert "truncated" in said[0] and "model.safetensors" in said[0]
    assert "Traceback" not in run.stderr + run.stdout and not (tmp_path / "eval").exists()
    # transformers: the same check, in this process (the same one-line error path, without a second start-up)
    from vimagen.cli import app as vimagen_app

    result = CliRunner().invoke(vimagen_app, [*EVAL, str(tmp_path / "eval"), "--policy", f"transformers:{broken}"])
    errors = [line for line in result.output.splitlines() if "error" in line]
    assert result.exit_code != 0 and len(errors) == 1 and "truncated" in errors[0], result.output
    assert "Traceback" not in result.output and isinstance(result.exception, SystemExit)
    assert not (tmp_path / "eval").exists()


def test_transformers_policy_drives_vimagen_eval(export, tmp_path):
    from vimagen.cli import app as vimagen_app

    args = ["eval", "--policy", f"transformers:{export}", "--tasks", "rotate", "--partitions", "L1", "--episodes",
            "1", "--max-steps", "1", "--max-tokens", "16", "--workers", "1", "--out", str(tmp_path / "eval")]
    run = CliRunner().invoke(vimagen_app, args)
    assert run.exit_code == 0, run.output
    assert "litevlp-m" in run.output  # the format the export's record names


def test_eval_every_under_torchrun_with_two_processes(tiny, litevlp_m, tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "litevlp_train.cli", "train", "--data", str(litevlp_m), "--model", str(tiny), "--out", str(out),
           "--use_cpu", "True", "--max_steps", "2", "--eval_every", "1", "--held_out", str(litevlp_m),
           "--held_out_samples", "2", "--max_samples", "4", "--per_device_train_batch_size", "1",
           "--save_steps", "1000", "--report_to", "none", "--logging_steps", "1", "--cache_dir", str(tmp_path / "c")]
    # Its own process group: a run that deadlocks (ranks waiting on a collective) is killed whole at the timeout.
    proc = subprocess.Popen(cmd, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        said, _ = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        said, _ = proc.communicate()
        pytest.fail("torchrun with --eval_every did not finish in 300 s (ranks waiting on a collective)")
    assert proc.returncode == 0, said[-3000:]
    history = json.loads((out / "trainer_state.json").read_text())["log_history"]
    assert [h["step"] for h in history if "eval_loss" in h] == [1, 2]


def test_a_sample_over_the_sequence_limit_is_refused_naming_it(tiny, litevlp_m, hf_cache, tmp_path):
    from litevlp_train.data import ChatEncoder, DataError
    from litevlp_train.arguments import parse
    from litevlp_train.train import train

    assert ChatEncoder.from_pretrained(tiny).max_length == 8192  # the LLM's max_position_embeddings
    human, images, roles = request(litevlp_m, hf_cache)
    from PIL import Image

    pictures = [Image.fromarray(im) for im in images]
    with pytest.raises(DataError, match="over the limit of 40"):
        ChatEncoder.from_pretrained(tiny, max_length=40).encode(human, "answer", pictures, roles)
    args = parse(["--model", str(tiny), "--data", str(litevlp_m), "--output_dir", str(tmp_path / "r"),
                  "--max_seq_length", "40", "--max_steps", "1", "--use_cpu", "True", "--cache_dir", hf_cache,
                  "--report_to", "none"])
    with pytest.raises(DataError, match=r"^sample \S+: a sample of \d+ tokens") as err:
        train(*args)
    assert "\n" not in str(err.value)


def test_activation_checkpointing_reaches_the_model_non_reentrant(tiny, litevlp_m, hf_cache, tmp_path):
    from litevlp_train.arguments import parse
    from litevlp_train.train import train

    seen = []
    from litevlp_train.model import LiteVLPForConditionalGeneration

    original = LiteVLPForConditionalGeneration.activation_checkpointing_enable

    def spy(self, *args, **kwargs):
        seen.append(kwargs.get("activation_checkpointing_kwargs"))
        return original(self, *args, **kwargs)

    LiteVLPForConditionalGeneration.activation_checkpointing_enable = spy
    try:
        train(*parse(["--model", str(tiny), "--data", str(litevlp_m), "--output_dir", str(tmp_path / "r"),
                      "--gradient_checkpointing", "True", "--max_steps", "1", "--max_samples", "2",
                      "--per_device_train_batch_size", "2", "--use_cpu", "True", "--cache_dir", hf_cache,
                      "--report_to", "none", "--save_steps", "100"]))
    finally:
        LiteVLPForConditionalGeneration.activation_checkpointing_enable = original
    assert seen == [{"use_reentrant": False}]


def test_the_closed_loop_during_training_runs_moc_as_the_model_records(no_moc_run):
    from dataclasses import replace

    from litevlp_train.data import ChatEncoder
    from litevlp_train.model import load_model
    from litevlp_train.policy import LiteVLPPolicy
    from litevlp_train.trained_on import CONFIG_KEY, TrainedOn

    model, encoder = load_model(no_moc_run), ChatEncoder.from_pretrained(no_moc_run)
    assert LiteVLPPolicy.from_model(model, encoder).collator.moc.enabled is False  # --no-moc: evaluated without
    record = replace(TrainedOn.read(no_moc_run), moc=True, moc_eps=0.25, moc_scope="observations")
    setattr(model.config, CONFIG_KEY, record.to_dict())
    moc = LiteVLPPolicy.from_model(model, encoder).collator.moc
    assert (moc.enabled, moc.eps, moc.scope) == (True, 0.25, "observations")


def test_export_of_a_dynamic_tiling_run_tiles_as_its_training(no_moc_run, tmp_path):
    from PIL import Image

    from litevlp_train.data import ChatEncoder
    from litevlp_train.served import load_processor, user_message

    tiled = tmp_path / "tiled"  # the run's record as if trained with --max_tiles 2
    shutil.copytree(no_moc_run, tiled, ignore=shutil.ignore_patterns("checkpoint-*", "runs"))
    config = json.loads((tiled / "config.json").read_text())
    config["vimagen_trained_on"]["max_tiles"] = 2
    (tiled / "config.json").write_text(json.dumps(config))
    result = CliRunner().invoke(app, ["export-serving", str(tiled), str(tmp_path / "out")])
    assert result.exit_code == 0 and '"max_patches": 2' in result.output, result.output
    frame = Image.fromarray(np.random.default_rng(1).integers(0, 255, (128, 256, 3), dtype=np.uint8))
    trained = ChatEncoder.from_pretrained(tiled, max_tiles=2).tiles([frame])[0]
    processor = load_processor(tmp_path / "out")
    messages, images = user_message("<image0>\nnow", [frame])
    text = processor.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)
    kwargs = json.loads((tmp_path / "out" / "serving.json").read_text())["mm_processor_kwargs"]
    for given in ({}, kwargs):
        pixels = processor(text=text, images=images, return_tensors="pt", **given)["pixel_values"]
        assert pixels.shape[0] == trained.shape[0] == 3  # 2 tiles and the thumbnail, as training cut it
        torch.testing.assert_close(pixels, trained)
