"""The trainer for real runs, on CPU with the tiny model: figures through Trainer.log (tensorboard), group_by_length,
the image processor shared with moc-stats."""

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytestmark = pytest.mark.usefixtures("one_thread")

from litevlp_train.arguments import parse
from litevlp_train.data import ChatEncoder, ConversationDataset, load_sets
from litevlp_train.train import train


def run_args(tiny, data, out, hf_cache, *extra):
    return parse([
        "--model", str(tiny), "--data", str(data), "--output_dir", str(out), "--max_samples", "8",
        "--per_device_train_batch_size", "4", "--cache_dir", hf_cache, "--use_cpu", "True", "--seed", "0",
        "--learning_rate", "1e-3", "--save_steps", "1000", *extra,
    ])


def test_lengths_from_text_and_image_count_equal_the_encoded_lengths(tiny, litevlp_m, hf_cache):
    rows = load_sets([litevlp_m], cache_dir=hf_cache)
    dataset = ConversationDataset(rows, ChatEncoder.from_pretrained(tiny))
    lengths = dataset.lengths()
    assert len(lengths) == len(rows)
    assert lengths == [len(dataset[i].input_ids) for i in range(len(rows))]
    assert len(set(lengths)) > 3  # the set's samples differ in length: grouping has something to do


def test_figures_reach_tensorboard_and_group_by_length_trains(tiny, litevlp_m, hf_cache, tmp_path, monkeypatch):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from transformers.trainer_pt_utils import LengthGroupedSampler

    from litevlp_train.train import LiteVLPTrainer

    samplers = []
    original = LiteVLPTrainer._get_train_sampler

    def spy(self, *args, **kwargs):
        samplers.append(original(self, *args, **kwargs))
        return samplers[-1]

    monkeypatch.setenv("TENSORBOARD_LOGGING_DIR", str(tmp_path / "tb"))  # transformers 5's --logging_dir
    LiteVLPTrainer._get_train_sampler = spy
    try:
        out = train(*run_args(tiny, litevlp_m, tmp_path / "run", hf_cache, "--max_steps", "3", "--logging_steps",
                              "1", "--report_to", "tensorboard", "--train_sampling_strategy", "group_by_length"))
    finally:
        LiteVLPTrainer._get_train_sampler = original
    assert isinstance(samplers[0], LengthGroupedSampler)
    events = list((tmp_path / "tb").rglob("events.out.tfevents.*"))
    assert events, list((tmp_path / "tb").rglob("*"))
    acc = EventAccumulator(str(events[0].parent))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("train/loss", "train/moc_drop_rate", "train/tokens_per_second", "train/moc_image_tokens"):
        assert tag in tags, sorted(tags)
    drops = [e.value for e in acc.Scalars("train/moc_drop_rate")]
    assert len(drops) == 3 and all(0 < d < 1 for d in drops)  # real frames: some blocks static, some not
    assert all(e.value > 0 for e in acc.Scalars("train/tokens_per_second"))
    kept = [e.value for e in acc.Scalars("train/moc_kept_image_tokens")]
    image = [e.value for e in acc.Scalars("train/moc_image_tokens")]
    assert all(0 < k < i for k, i in zip(kept, image))
    assert (out / "model.safetensors").exists()


def test_moc_stats_with_a_checkpoint_counts_what_its_training_drops(tiny, litevlp_m, hf_cache):
    from typer.testing import CliRunner

    from litevlp_train import moc
    from litevlp_train.cli import app
    from litevlp_train.data import make_collator
    from litevlp_train.model import load_model
    from litevlp_train.stats import checkpoint_geometry, moc_stats

    processor, size, block = checkpoint_geometry(tiny)
    encoder = ChatEncoder.from_pretrained(tiny)
    assert type(processor) is type(encoder.image_processor) and (size, block) == (112, 28)
    stats = moc_stats([litevlp_m], moc.MOCConfig(), size, block, image_processor=processor, limit=8)
    dataset = ConversationDataset(load_sets([litevlp_m], cache_dir=hf_cache), encoder)
    batch = make_collator(load_model(tiny), encoder, moc.MOCConfig())([dataset[i] for i in range(8)])
    assert (stats.total.image_tokens, stats.total.kept) == (batch["moc_keep"].numel(), int(batch["moc_keep"].sum()))
    result = CliRunner().invoke(app, ["moc-stats", "--data", str(litevlp_m), "--model", str(tiny), "--limit", "8"])
    assert result.exit_code == 0, result.output
    assert f"{type(processor).__name__}, 112-pixel tiles, 28-pixel blocks" in result.output
    assert f"{stats.total.reduction:.1%}" in result.output


LORA_RUN = """
import sys, time, torch
torch.set_num_threads(1)
from litevlp_train.model import LiteVLPForConditionalGeneration
from litevlp_train.arguments import parse
from litevlp_train.train import train
from pathlib import Path

forward, calls = LiteVLPForConditionalGeneration.forward, []

def hang_at_step_three(self, *args, **kwargs):
    calls.append(1)
    if len(calls) == 3:  # checkpoint-2 is written: wait here for the kill -9
        Path(sys.argv[1], "..", "at-step-3").resolve().touch()
        time.sleep(600)
    return forward(self, *args, **kwargs)

if __name__ == "__main__":
    LiteVLPForConditionalGeneration.forward = hang_at_step_three
    train(*parse(sys.argv[2:]))
"""


def lora_argv(tiny, data, out, hf_cache):
    return ["--model", str(tiny), "--data", str(data), "--output_dir", str(out), "--max_samples", "4",
            "--per_device_train_batch_size", "2", "--save_steps", "2", "--max_steps", "4", "--cache_dir", hf_cache,
            "--use_cpu", "True", "--learning_rate", "1e-3", "--seed", "0", "--lora_r", "4", "--lora_alpha", "8",
            "--lora_dropout", "0.1"]


def test_lora_trains_adapters_and_projector_resumes_after_kill_9_and_merges(tiny, litevlp_m, hf_cache, tmp_path):
    pytest.importorskip("peft")
    import os
    import signal
    import subprocess
    import sys
    import time

    from safetensors.torch import load_file
    from typer.testing import CliRunner

    from litevlp_train import moc
    from litevlp_train.cli import app
    from litevlp_train.model import load_model
    from litevlp_train.train import build
    from litevlp_train.trained_on import TrainedOn

    # The run to be killed starts first: its start-up (importing torch, transformers, peft) overlaps what follows.
    killed = tmp_path / "killed"
    script = tmp_path / "run.py"
    script.write_text(LORA_RUN)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    proc = subprocess.Popen([sys.executable, str(script), str(killed), *lora_argv(tiny, litevlp_m, killed, hf_cache)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # Only the adapters, the projector and MOC's length embedding train.
        model = build(*parse(lora_argv(tiny, litevlp_m, tmp_path / "probe", hf_cache)))[0]
        trainable = [n for n, p in model.named_parameters() if p.requires_grad]
        assert trainable and all(
            ".lora_A." in n or ".lora_B." in n or "multi_modal_projector.modules_to_save." in n
            or "moc_length_embedding.modules_to_save." in n for n in trainable), trainable
        assert any("language_model" in n and ".lora_A." in n for n in trainable)
        assert not any("vision_tower" in n for n in trainable)

        straight = tmp_path / "straight"
        train(*parse(lora_argv(tiny, litevlp_m, straight, hf_cache)))
        adapter = load_file(straight / "adapter_model.safetensors")
        assert not (straight / "model.safetensors").exists() and not (straight / "config.json").exists()
        assert any("multi_modal_projector" in k for k in adapter) and any("lora_B" in k for k in adapter)
        assert any(v.abs().max() > 0 for k, v in adapter.items() if "lora_B" in k)  # B starts at zero: it trained

        deadline = time.monotonic() + 600
        while not (tmp_path / "at-step-3").exists():
            assert proc.poll() is None, "the run ended before step 3"
            assert time.monotonic() < deadline, "the run never reached step 3"
            time.sleep(0.5)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert (killed / "checkpoint-2" / "trainer_state.json").exists() and not (killed / "checkpoint-4").exists()
    train(*parse(lora_argv(tiny, litevlp_m, killed, hf_cache)))  # the same command again resumes
    state = __import__("json").loads((killed / "checkpoint-4" / "trainer_state.json").read_text())
    assert state["global_step"] == 4
    resumed = load_file(killed / "adapter_model.safetensors")
    assert resumed.keys() == adapter.keys()
    for key in adapter:  # the same adapter, projector and length-embedding weights as the run never killed
        torch.testing.assert_close(resumed[key], adapter[key], msg=key)

    # merge: a plain native checkpoint with the LoRA run's record, equal to base + adapter.
    result = CliRunner().invoke(app, ["merge", str(straight), str(tmp_path / "merged")])
    assert result.exit_code == 0, result.output
    merged = tmp_path / "merged"
    assert (merged / "model.safetensors").exists() and not (merged / "adapter_config.json").exists()
    assert TrainedOn.read(merged).format == "litevlp-m"
    from peft import PeftModel

    encoder = ChatEncoder.from_pretrained(merged)
    dataset = ConversationDataset(load_sets([litevlp_m], cache_dir=hf_cache), encoder)
    plain = load_model(merged).eval()
    batch = __import__("litevlp_train.data", fromlist=["make_collator"]).make_collator(
        plain, encoder, moc.MOCConfig())([dataset[i] for i in range(2)])
    with_adapter = PeftModel.from_pretrained(load_model(tiny), straight).eval()
    with torch.no_grad():
        torch.testing.assert_close(plain(**batch).logits, with_adapter(**batch).logits, atol=1e-4, rtol=1e-4)
    again = CliRunner().invoke(app, ["merge", str(straight), str(merged)])
    assert again.exit_code == 2 and "exists" in again.output
    unmerged = CliRunner().invoke(app, ["merge", str(tiny), str(tmp_path / "m2")])
    assert unmerged.exit_code == 2 and "adapter_config.json" in unmerged.output

    # The merged checkpoint drives vimagen eval end to end (format from its record); the adapter alone is refused.
    from vimagen.cli import app as vimagen_app

    args = ["eval", "--policy", f"litevlp:{merged}", "--tasks", "rotate", "--partitions", "L1", "--episodes", "1",
            "--max-steps", "1", "--workers", "1", "--out", str(tmp_path / "eval")]
    run = CliRunner().invoke(vimagen_app, args)
    assert run.exit_code == 0, run.output
    import pyarrow.parquet as pq

    rows = [r for s in (tmp_path / "eval").glob("*.parquet") for r in pq.ParquetFile(s).read().to_pylist()]
    assert len(rows) == 1 and rows[0]["steps"] == 1 and rows[0]["step_records"][0]["answer"]
    refused = CliRunner().invoke(vimagen_app, [*args[:2], f"litevlp:{straight}", *args[3:-1], str(tmp_path / "e2")])
    assert refused.exit_code != 0 and "litevlp-train merge" in refused.output


PLAIN_LOGITS = """
import json, sys
import torch
from PIL import Image
from transformers import AutoImageProcessor, AutoModelForImageTextToText, AutoTokenizer

# What InternVLProcessor does (it needs torchvision for its video half, not installed on the test machines): the chat
# template puts <IMG_CONTEXT> where each image is; each expands to <img> + <IMG_CONTEXT> x tokens per tile + </img>.
out, request = sys.argv[1], json.loads(open(sys.argv[2]).read())
tok = AutoTokenizer.from_pretrained(out)
processor = AutoImageProcessor.from_pretrained(out)
seq = json.loads(open(out + "/processor_config.json").read())["image_seq_length"]
images = [Image.open(p).convert("RGB") for p in request["images"]]
content = [{"type": "image"} if part is None else {"type": "text", "text": part} for part in request["parts"]]
text = tok.apply_chat_template([{"role": "user", "content": content}], tokenize=False, add_generation_prompt=True)
text = text.replace("<IMG_CONTEXT>", "<img>" + "<IMG_CONTEXT>" * seq + "</img>")
ids = tok(text, add_special_tokens=False, return_tensors="pt")["input_ids"]
pixels = processor(images=images, return_tensors="pt")["pixel_values"]
model = AutoModelForImageTextToText.from_pretrained(out).eval()
assert type(model).__name__ == "InternVLForConditionalGeneration"
with torch.no_grad():
    logits = model(input_ids=ids, pixel_values=pixels).logits
torch.save({"ids": ids, "logits": logits}, sys.argv[3])
assert not any(m.startswith("litevlp_train") for m in sys.modules), "litevlp_train was imported"
"""


def test_export_serving_loads_in_plain_transformers_with_the_logits_of_moc_off(tiny, litevlp_m, hf_cache, tmp_path):
    import json
    import os
    import re
    import subprocess
    import sys

    from safetensors.torch import load_file
    from typer.testing import CliRunner

    from litevlp_train import moc
    from litevlp_train.cli import app
    from litevlp_train.data import decode_images, make_collator, prompt_order, row_turns
    from litevlp_train.model import load_model

    trained = tmp_path / "trained"  # a checkpoint whose length embedding is not zero, as after MOC training
    model = load_model(tiny)
    with torch.no_grad():
        model.moc_length_embedding.embedding.weight[1:].normal_()
    model.save_pretrained(trained)
    for name in ("tokenizer.json", "tokenizer_config.json", "chat_template.jinja", "preprocessor_config.json",
                 "processor_config.json"):
        if (tiny / name).exists():
            (trained / name).write_bytes((tiny / name).read_bytes())
    refused = CliRunner().invoke(app, ["export-serving", str(trained), str(tmp_path / "served")])
    assert refused.exit_code == 2 and "trained with MOC" in refused.output  # no record: the trained embedding says so
    result = CliRunner().invoke(app, ["export-serving", str(trained), str(tmp_path / "served"), "--drop-moc"])
    assert result.exit_code == 0, result.output
    served = tmp_path / "served"
    config = json.loads((served / "config.json").read_text())
    assert config["architectures"] == ["InternVLForConditionalGeneration"] and "moc_max_run" not in config
    assert not any(k.startswith("moc_") for k in load_file(served / "model.safetensors"))

    rows = load_sets([litevlp_m], cache_dir=hf_cache)
    i = max(range(len(rows)), key=lambda k: len(rows[k]["images"]))  # a multi-image sample
    human, _ = row_turns(rows[i])
    images = decode_images(rows[i]["images"])
    order = prompt_order(human, len(images))
    paths = []
    for n, k in enumerate(order):
        paths.append(str(tmp_path / f"image{n}.png"))
        images[k].save(paths[-1])
    pieces = re.split(r"<image\d*>\n?", human)  # as openai:URL sends them: the template writes the newline
    parts = [p for piece in pieces for p in (None, piece)][1:]  # image slots between the text pieces
    (tmp_path / "request.json").write_text(json.dumps({"parts": parts, "images": paths}))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
    run = subprocess.run([sys.executable, "-c", PLAIN_LOGITS, str(served), str(tmp_path / "request.json"),
                          str(tmp_path / "plain.pt")], env=env, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    plain = torch.load(tmp_path / "plain.pt")

    encoder = ChatEncoder.from_pretrained(trained)
    batch = make_collator(model, encoder, moc.MOCConfig(enabled=False))(
        [encoder.encode(human, None, images, rows[i]["image_roles"])])
    assert torch.equal(batch["input_ids"], plain["ids"])  # the served prompt is the trained one, token for token
    with torch.no_grad():
        logits = load_model(trained).eval()(**{k: v for k, v in batch.items() if k != "labels"}).logits
    torch.testing.assert_close(logits, plain["logits"])
    again = CliRunner().invoke(app, ["export-serving", str(trained), str(served)])
    assert again.exit_code == 2 and "exists" in again.output


def test_the_closed_loop_during_training_asks_in_the_layout_the_model_learned(tiny, monkeypatch):
    """A run trained on litevlp-m with another image order and history is asked that way in its own closed loop
    (not with EvalOptions' defaults); a loop in another format keeps that format's defaults."""
    from types import SimpleNamespace

    from litevlp_train.callbacks import ClosedLoop
    from litevlp_train.model import load_model
    from litevlp_train.trained_on import CONFIG_KEY, TrainedOn
    from vimagen.evaluation import loop

    model = load_model(tiny)
    setattr(model.config, CONFIG_KEY, TrainedOn("litevlp-m", "interleaved", 1).to_dict())
    asked = []

    def episode(world, task, partition, seed, policy, options):
        asked.append(options)
        return SimpleNamespace(success=False, parse_failures=1, steps=[])

    monkeypatch.setattr(loop, "evaluate_episode", episode)
    encoder = ChatEncoder.from_pretrained(tiny)
    ClosedLoop(encoder, ["follow_order"], 1, format="litevlp-m")(model)
    ClosedLoop(encoder, ["follow_order"], 1, format="d-inbc")(model)
    assert [(o.format, o.image_order, o.max_history) for o in asked] == [
        ("litevlp-m", "interleaved", 1), ("d-inbc", "collection", 4)]
