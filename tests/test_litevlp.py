"""The LiteVLP trainer on CPU with a tiny random checkpoint and real litevlp-m samples."""

import json

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")
pytestmark = pytest.mark.usefixtures("one_thread")

from typer.testing import CliRunner

from converters.parse import parse_answer
from litevlp_train import moc
from litevlp_train.arguments import parse
from litevlp_train.cli import app
from litevlp_train.data import (
    IGNORE_INDEX,
    ChatEncoder,
    ConversationDataset,
    DataError,
    decode_images,
    load_sets,
    make_collator,
    prompt_order,
    row_turns,
)
from litevlp_train.model import LiteVLPForConditionalGeneration, ModelError, freeze_vision, load_model
from litevlp_train.train import train


@pytest.fixture(scope="module")
def rows(litevlp_m, hf_cache):
    return load_sets([litevlp_m], cache_dir=hf_cache)


@pytest.fixture(scope="module")
def encoder(tiny):
    return ChatEncoder.from_pretrained(tiny)


def multi_image_indices(rows, n):
    """Rows with goal images first (follow_order), then others: the interesting samples for MOC."""
    roles = rows["image_roles"]
    ranked = sorted(range(len(rows)), key=lambda i: (-("goal" in roles[i]), -len(roles[i]), i))
    return ranked[:n]


def test_labels_mask_everything_but_the_answers(rows, encoder, tiny):
    model = load_model(tiny)
    dataset = ConversationDataset(rows, encoder)
    picks = multi_image_indices(rows, 3)
    batch = make_collator(model, encoder, moc.MOCConfig(enabled=False))([dataset[i] for i in picks])
    tok = encoder.tokenizer
    for b, i in enumerate(picks):
        _, answer = row_turns(rows[i])
        labels = batch["labels"][b]
        learned = batch["input_ids"][b][labels != IGNORE_INDEX]
        assert tok.decode(learned) == answer + tok.eos_token
        # The learned tokens are one contiguous span at the end of the sample (then padding).
        positions = torch.nonzero(labels != IGNORE_INDEX).flatten()
        assert positions.tolist() == list(range(positions[0], positions[-1] + 1))
        assert int(batch["attention_mask"][b].sum()) == positions[-1] + 1
        n_images = len(rows[i]["images"])
        ids = batch["input_ids"][b]
        assert int((ids == encoder.context_id).sum()) == n_images * encoder.image_seq_length
        assert int((ids == encoder.start_id).sum()) == int((ids == encoder.end_id).sum()) == n_images
    assert batch["pixel_values"].shape[0] == sum(len(rows[i]["images"]) for i in picks)


def test_mismatched_image_tags_are_refused(encoder, rows):
    human, answer = row_turns(rows[0])
    images = decode_images(rows[0]["images"])
    with pytest.raises(DataError, match="refers to images"):
        encoder.encode(human.replace("<image0>", ""), answer, images, rows[0]["image_roles"])


def test_image_tags_order_the_images():
    assert prompt_order("<image1>\nA <image0>\nB", 2) == [1, 0]
    assert prompt_order("<image>\nWhere is it? <image>", 2) == [0, 1]  # the aux sets' untagged form
    with pytest.raises(DataError, match="exactly once"):
        prompt_order("<image0> <image0>", 2)


def test_dynamic_tiling_expands_each_tile(tiny, rows):
    i = multi_image_indices(rows, 1)[0]
    human, answer = row_turns(rows[i])
    encoder = ChatEncoder.from_pretrained(tiny, max_tiles=6)
    f = encoder.encode(human, answer, decode_images(rows[i]["images"]), rows[i]["image_roles"])
    tiles = [im.shape[0] for im in f.images]
    assert all(t > 1 for t in tiles)  # a 256x128 frame: 2x1 tiles and the thumbnail
    ids = torch.tensor(f.input_ids)
    assert int((ids == encoder.context_id).sum()) == sum(tiles) * encoder.image_seq_length
    p = moc.plan(f.images, f.roles, 28, moc.MOCConfig())
    assert p.keep.numel() == sum(tiles) * encoder.image_seq_length


def test_pixel_shuffle_token_order_is_row_major_over_28_pixel_blocks(tiny):
    """MOC's block geometry: token k of a tile is the 2x2 patch square at row k // g, column k % g."""
    model = load_model(tiny)
    grid = 8  # patches per side
    rows_, cols = torch.meshgrid(torch.arange(grid), torch.arange(grid), indexing="ij")
    features = torch.stack([rows_, cols], -1).float().reshape(1, grid, grid, 2)
    shuffled = model.model.pixel_shuffle(features).reshape(-1, 8)  # (tokens, 2x2 patches x (row, col))
    for k, token in enumerate(shuffled):
        r, c = divmod(k, grid // 2)
        patches = {(int(token[2 * j]), int(token[2 * j + 1])) for j in range(4)}
        assert patches == {(2 * r + dr, 2 * c + dc) for dr in (0, 1) for dc in (0, 1)}
    assert model.moc_block == 28


def test_moc_forward_with_nothing_dropped_equals_the_plain_forward(rows, encoder, tiny):
    from transformers import InternVLForConditionalGeneration

    model = load_model(tiny).eval()
    with torch.no_grad():  # a trained length embedding: only the length-1 row must stay zero
        torch.nn.init.normal_(model.moc_length_embedding.embedding.weight)
        model.moc_length_embedding.embedding.weight[0].zero_()
    dataset = ConversationDataset(rows, encoder)
    features = [dataset[i] for i in multi_image_indices(rows, 2)]
    plain = make_collator(model, encoder, moc.MOCConfig(enabled=False))(features)
    nothing = make_collator(model, encoder, moc.MOCConfig(eps=-1.0))(features)
    assert torch.equal(plain["input_ids"], nothing["input_ids"]) and nothing["moc_keep"].all()
    with torch.no_grad():
        a = model(**plain).logits
        b = model(**nothing).logits
        native = InternVLForConditionalGeneration.from_pretrained(tiny).eval()
        c = native(
            input_ids=plain["input_ids"], attention_mask=plain["attention_mask"], pixel_values=plain["pixel_values"]
        ).logits
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    torch.testing.assert_close(a, c)


def test_moc_drops_tokens_of_identical_images_in_the_sequence(encoder, tiny, rows):
    model = load_model(tiny).eval()
    i = multi_image_indices(rows, 1)[0]
    human, answer = row_turns(rows[i])
    images = decode_images(rows[i]["images"])
    same = [images[0]] * len(images)  # every later image repeats the first: all its blocks are static
    f = encoder.encode(human, answer, same, rows[i]["image_roles"])
    batch = make_collator(model, encoder, moc.MOCConfig())([f])
    n = len(images) * encoder.image_seq_length
    assert batch["moc_keep"].tolist() == [True] * encoder.image_seq_length + [False] * (n - encoder.image_seq_length)
    assert batch["moc_lengths"].tolist() == [len(images)] * encoder.image_seq_length
    assert batch["input_ids"].shape[1] == len(f.input_ids) - (n - encoder.image_seq_length)
    with torch.no_grad():
        out = model(**batch)
    assert torch.isfinite(out.loss)


def test_save_load_round_trip_in_the_native_layout(tiny, rows, encoder, tmp_path):
    from transformers import InternVLForConditionalGeneration

    model = load_model(tiny).eval()
    with torch.no_grad():
        torch.nn.init.normal_(model.moc_length_embedding.embedding.weight[1:])
    model.save_pretrained(tmp_path / "ckpt")
    again = LiteVLPForConditionalGeneration.from_pretrained(tmp_path / "ckpt").eval()
    for (k, v), (k2, v2) in zip(model.state_dict().items(), again.state_dict().items()):
        assert k == k2 and torch.equal(v, v2), k
    assert json.loads((tmp_path / "ckpt" / "config.json").read_text())["model_type"] == "internvl"
    native = InternVLForConditionalGeneration.from_pretrained(tmp_path / "ckpt")
    assert torch.equal(native.lm_head.weight, model.lm_head.weight)
    freeze_vision(again)
    trainable = {n for n, p in again.named_parameters() if p.requires_grad}
    assert not any(n.startswith("model.vision_tower") for n in trainable)
    assert any(n.startswith("model.multi_modal_projector") for n in trainable)
    assert "moc_length_embedding.embedding.weight" in trainable


def test_load_refuses_an_original_layout_checkpoint(tmp_path):
    (tmp_path / "config.json").write_text(json.dumps({"model_type": "internvl_chat"}))
    with pytest.raises(ModelError, match="convert-internvl2"):
        load_model(tmp_path)


def request_from_row(row):
    """A policy request as `vimagen eval` builds it, from a converted sample."""
    import numpy as np

    from vimagen.evaluation.policies.base import Request

    human, _ = row_turns(row)
    images = tuple(np.asarray(im) for im in decode_images(row["images"]))
    return Request(
        id=row["id"], format=row["set"], task=row["task"], partition=row["partition"], seed=0, step=row["step"],
        human=human, images=images, image_roles=tuple(row["image_roles"]), detections=(),
    )


@pytest.fixture(scope="module")
def overfit(litevlp_m, tiny, hf_cache, tmp_path_factory):
    """The tiny model trained for 100 steps on 2 real litevlp-m samples of 4-5 images (one batch). It then repeats
    their answers; 60 steps were not enough (measured, stop 36). 100 steps on 4 samples took 34 s, these 22 s."""
    out = tmp_path_factory.mktemp("overfit") / "run"
    args = parse([
        "--model", str(tiny), "--data", str(litevlp_m), "--output_dir", str(out), "--max_samples", "2",
        "--max_steps", "100", "--per_device_train_batch_size", "2", "--learning_rate", "1e-2",
        "--logging_steps", "50", "--save_steps", "1000", "--cache_dir", hf_cache, "--use_cpu", "True",
        "--seed", "0",
    ])
    train(*args)
    return out


def test_overfit_two_samples_then_greedy_generation_reproduces_the_answers(overfit, rows, encoder, tiny):
    from litevlp_train.policy import make_policy

    # MOC was at work: the two samples' batch loses image tokens (and trains their length embeddings).
    batch = make_collator(load_model(tiny), encoder, moc.MOCConfig())(
        [ConversationDataset(rows, encoder)[i] for i in range(2)]
    )
    assert 0 < int((~batch["moc_keep"]).sum()) < batch["moc_keep"].numel()
    assert (overfit / "model.safetensors").exists() and (overfit / "preprocessor_config.json").exists()
    policy = make_policy(str(overfit), device="cpu", seed=3)  # options that do not apply are ignored
    for i in range(2):
        request = request_from_row(rows[i])
        _, answer = row_turns(rows[i])
        got = policy(request)
        assert got == answer, (i, got, answer)
        assert len(parse_answer(got)) >= 1
    policy.close()


def test_vimagen_eval_runs_the_litevlp_policy_end_to_end(overfit, tmp_path):
    pytest.importorskip("vimagen.evaluation.policies")
    import pyarrow.parquet as pq

    from litevlp_train.trained_on import TrainedOn
    from vimagen.cli import app as vimagen_app

    # The checkpoint records what it was trained on; eval defaults to it (no --format given).
    assert TrainedOn.read(overfit) == TrainedOn("litevlp-m", "collection", 4, ("litevlp-m",), moc=True, moc_eps=1e-5,
                                                moc_scope="all", max_tiles=1, image_size=112)
    out = tmp_path / "eval"
    args = ["eval", "--policy", f"litevlp:{overfit}", "--tasks", "rotate,follow_order",
            "--partitions", "L1", "--episodes", "1", "--max-steps", "2", "--workers", "1", "--out", str(out)]
    result = CliRunner().invoke(vimagen_app, args)
    assert result.exit_code == 0, result.output
    assert "was trained on litevlp-m (image order collection, history 4)" in result.output
    config = json.loads((out / "eval.json").read_text())["config"]
    assert (config["format"], config["image_order"], config["max_history"]) == ("litevlp-m", "collection", 4)
    rows = [r for shard in out.glob("*.parquet") for r in pq.ParquetFile(shard).read().to_pylist()]
    assert len(rows) == 2 and {r["task"] for r in rows} == {"rotate", "follow_order"}
    assert all(r["steps"] >= 1 and r["policy"] == f"litevlp:{overfit}" for r in rows)
    # The model answered every step (whether the answer reads as an action is the model's business, not the loop's).
    assert all(s["answer"].startswith("Step ") for r in rows for s in r["step_records"])
    bad = CliRunner().invoke(vimagen_app, [*args[:2], f"litevlp:{tmp_path / 'nothing'}", *args[3:-1],
                                           str(tmp_path / "eval2")])
    assert bad.exit_code != 0 and "config.json not found" in bad.output
    assert not (tmp_path / "eval2").exists()
    # Another format than the training's: one line, nothing written; --force-format evaluates it anyway.
    short = [*args[:-1], str(tmp_path / "eval3"), "--tasks", "rotate", "--max-steps", "1"]
    other = CliRunner().invoke(vimagen_app, [*short, "--format", "d-inbc"])
    assert other.exit_code != 0 and "--force-format" in other.output and "--format d-inbc" in other.output
    assert len(other.output.strip().splitlines()) == 1 and not (tmp_path / "eval3").exists()
    history = CliRunner().invoke(vimagen_app, [*short, "--max-history", "2"])
    assert history.exit_code != 0 and "--max-history 2" in history.output
    forced = CliRunner().invoke(vimagen_app, [*short, "--format", "d-inbc", "--force-format"])
    assert forced.exit_code == 0, forced.output
    assert json.loads((tmp_path / "eval3" / "eval.json").read_text())["config"]["format"] == "d-inbc"


def test_training_resumes_from_its_last_checkpoint(litevlp_m, tiny, hf_cache, tmp_path, monkeypatch):
    from safetensors.torch import load_file

    def run(out, steps):
        common = ["--model", str(tiny), "--data", str(litevlp_m), "--output_dir", str(out), "--max_samples", "4",
                  "--per_device_train_batch_size", "2", "--save_steps", "2", "--cache_dir", hf_cache,
                  "--use_cpu", "True", "--learning_rate", "1e-3", "--seed", "0"]
        train(*parse(common + ["--max_steps", str(steps)]))

    class Killed(Exception):
        pass

    calls, kill_at = [], [None]

    def counted(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == kill_at[0]:
            raise Killed  # as if the process died during this step
        return forward(self, *args, **kwargs)

    forward = LiteVLPForConditionalGeneration.forward
    monkeypatch.setattr(LiteVLPForConditionalGeneration, "forward", counted)
    straight = tmp_path / "straight"
    run(straight, 4)
    killed = tmp_path / "killed"
    calls.clear()
    kill_at[0] = 3  # step 3, after checkpoint-2 was written
    with pytest.raises(Killed):
        run(killed, 4)
    assert (killed / "checkpoint-2" / "trainer_state.json").exists()
    assert (killed / "checkpoint-2" / "preprocessor_config.json").exists()  # a whole native checkpoint
    assert not (killed / "model.safetensors").exists()
    (killed / "checkpoint-3").mkdir()  # a checkpoint cut short by the kill (no trainer_state.json): skipped
    calls.clear()
    kill_at[0] = None
    run(killed, 4)
    assert len(calls) == 2  # steps 3 and 4 only
    state = json.loads((killed / "checkpoint-4" / "trainer_state.json").read_text())
    assert state["global_step"] == 4
    a, b = load_file(straight / "model.safetensors"), load_file(killed / "model.safetensors")
    assert a.keys() == b.keys()
    for key in a:  # the resumed run continued from the checkpoint's weights, optimizer and data order
        torch.testing.assert_close(a[key], b[key], msg=key)


def test_cli_make_tiny_moc_stats_and_errors(litevlp_m, tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["make-tiny", str(tmp_path / "t")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "t" / "model.safetensors").exists()
    again = runner.invoke(app, ["make-tiny", str(tmp_path / "t")])
    assert again.exit_code == 2 and "not empty" in again.output
    stats = runner.invoke(app, ["moc-stats", "--data", str(litevlp_m), "--limit", "6"])
    assert stats.exit_code == 0, stats.output
    assert "reduction" in stats.output and "all" in stats.output
    bad = runner.invoke(app, ["train", "--data", str(tmp_path), "--model", str(tmp_path / "t"), "--out",
                              str(tmp_path / "o")])
    assert bad.exit_code == 2 and "meta.json not found" in bad.output
    assert not (tmp_path / "o").exists()


def original_layout(native_state: dict) -> dict:
    """The remote-code names of InternVL2 (vision_model / mlp1 / language_model), written out here for the test."""
    out = {}
    for key, value in native_state.items():
        if key.startswith("moc_length_embedding"):
            continue
        k = key
        if ".attention.q_proj." in k or ".attention.k_proj." in k or ".attention.v_proj." in k:
            continue
        k = k.replace("model.vision_tower.embeddings.cls_token", "vision_model.embeddings.class_embedding")
        k = k.replace("model.vision_tower.embeddings.position_embeddings", "vision_model.embeddings.position_embedding")
        k = k.replace(
            "model.vision_tower.embeddings.patch_embeddings.projection", "vision_model.embeddings.patch_embedding"
        )
        k = k.replace("model.vision_tower.encoder.layer.", "vision_model.encoder.layers.")
        k = k.replace(".attention.projection_layer.", ".attn.proj.")
        k = k.replace(".layernorm_before.", ".norm1.").replace(".layernorm_after.", ".norm2.")
        k = k.replace(".lambda_1", ".ls1").replace(".lambda_2", ".ls2")
        k = k.replace("model.multi_modal_projector.layer_norm.", "mlp1.0.")
        k = k.replace("model.multi_modal_projector.linear_1.", "mlp1.1.")
        k = k.replace("model.multi_modal_projector.linear_2.", "mlp1.3.")
        k = k.replace("model.language_model.", "language_model.model.").replace("lm_head.", "language_model.lm_head.")
        out[k] = value
    for key in native_state:
        if key.endswith(".attention.q_proj.weight") or key.endswith(".attention.q_proj.bias"):
            kind = key.rsplit(".", 1)[1]
            layer = key.split(".")[4]
            parts = [native_state[key.replace("q_proj", name)] for name in ("q_proj", "k_proj", "v_proj")]
            out[f"vision_model.encoder.layers.{layer}.attn.qkv.{kind}"] = torch.cat(parts)
    return out


def test_convert_internvl2_maps_the_original_layout(tiny, tmp_path):
    from safetensors.torch import save_file
    from transformers import AutoTokenizer

    from litevlp_train.convert_internvl2 import convert
    from litevlp_train.presets import tiny_config

    tokenizer = AutoTokenizer.from_pretrained(tiny)
    config = tiny_config(tokenizer)
    config.vision_config.attention_bias = True  # InternViT's qkv has a bias
    torch.manual_seed(1)
    reference = LiteVLPForConditionalGeneration(config).eval()
    source = tmp_path / "InternVL2-tiny"
    source.mkdir()
    save_file({k: v.contiguous() for k, v in original_layout(reference.state_dict()).items()},
              str(source / "model.safetensors"))
    v, t = config.vision_config, config.text_config
    (source / "config.json").write_text(json.dumps({
        "model_type": "internvl_chat", "architectures": ["InternVLChatModel"], "template": "Hermes-2",
        "downsample_ratio": 0.5, "select_layer": -1, "ps_version": "v2", "force_image_size": 56,
        "vision_config": {"model_type": "intern_vit_6b", "hidden_size": v.hidden_size, "image_size": 56,
                          "patch_size": 14, "num_hidden_layers": v.num_hidden_layers,
                          "num_attention_heads": v.num_attention_heads, "intermediate_size": v.intermediate_size,
                          "qkv_bias": True, "qk_normalization": False, "norm_type": "layer_norm",
                          "layer_norm_eps": 1e-6, "hidden_act": "gelu"},
        "llm_config": {"model_type": "qwen2", "architectures": ["Qwen2ForCausalLM"], "hidden_size": t.hidden_size,
                       "num_hidden_layers": t.num_hidden_layers, "num_attention_heads": t.num_attention_heads,
                       "num_key_value_heads": t.num_key_value_heads, "intermediate_size": t.intermediate_size,
                       "vocab_size": t.vocab_size, "max_position_embeddings": 8192, "rms_norm_eps": 1e-6,
                       "tie_word_embeddings": False},
    }))
    tokenizer.save_pretrained(source)
    native = convert(source, tmp_path / "native")
    converted = load_model(native).eval()
    ids = torch.tensor([[1, 3] + [tokenizer.context_image_token_id] * 4 + [4, 20, 30, 40]])
    pixels = torch.randn(1, 3, 56, 56)
    with torch.no_grad():
        a = reference(input_ids=ids, pixel_values=pixels).logits
        b = converted(input_ids=ids, pixel_values=pixels).logits
    torch.testing.assert_close(a, b)
    with pytest.raises(FileExistsError):
        convert(source, native)
    bad = runner_invoke(["convert-internvl2", str(tiny), str(tmp_path / "x")])
    assert bad.exit_code == 2 and "not an original InternVL2" in bad.output


def runner_invoke(args):
    return CliRunner().invoke(app, args)


def assert_length_embedding_zero(model_or_file):
    """Every row of the run-length embedding is zero (a pretrained model starts unchanged under MOC)."""
    if isinstance(model_or_file, LiteVLPForConditionalGeneration):
        weight = model_or_file.moc_length_embedding.embedding.weight.detach()
    else:
        from safetensors.torch import load_file

        weight = load_file(model_or_file)["moc_length_embedding.embedding.weight"]
    assert weight.shape[0] == moc.DEFAULT_MAX_RUN and weight.abs().max() == 0, weight.abs().max()


def test_length_embedding_is_zero_on_a_freshly_built_model():
    from litevlp_train.presets import tiny_config
    from litevlp_train.tokenizer import build_tokenizer, template_corpus

    torch.manual_seed(0)
    model = LiteVLPForConditionalGeneration(tiny_config(build_tokenizer(template_corpus())))
    assert_length_embedding_zero(model)
    # ...while the other embeddings got transformers' random init (the init ran at all).
    assert model.get_input_embeddings().weight.std() > 0.01


def test_length_embedding_is_zero_after_make_tiny(tiny, tmp_path):
    assert_length_embedding_zero(tiny / "model.safetensors")
    assert_length_embedding_zero(load_model(tiny))
    result = runner_invoke(["make-tiny", str(tmp_path / "t"), "--seed", "3"])
    assert result.exit_code == 0, result.output
    assert_length_embedding_zero(tmp_path / "t" / "model.safetensors")


def test_length_embedding_is_zero_after_convert_internvl2(tiny, tmp_path):
    from safetensors.torch import save_file
    from transformers import AutoTokenizer

    from litevlp_train.convert_internvl2 import convert
    from litevlp_train.presets import tiny_config

    tokenizer = AutoTokenizer.from_pretrained(tiny)
    config = tiny_config(tokenizer)
    reference = LiteVLPForConditionalGeneration(config)
    source = tmp_path / "InternVL2-tiny"
    source.mkdir()
    save_file({k: v.contiguous() for k, v in original_layout(reference.state_dict()).items()},
              str(source / "model.safetensors"))
    v, t = config.vision_config, config.text_config
    (source / "config.json").write_text(json.dumps({
        "model_type": "internvl_chat", "downsample_ratio": 0.5, "force_image_size": 56,
        "vision_config": {"hidden_size": v.hidden_size, "image_size": 56, "patch_size": 14,
                          "num_hidden_layers": v.num_hidden_layers, "num_attention_heads": v.num_attention_heads,
                          "intermediate_size": v.intermediate_size, "qkv_bias": False},
        "llm_config": {"model_type": "qwen2", "hidden_size": t.hidden_size, "num_hidden_layers": t.num_hidden_layers,
                       "num_attention_heads": t.num_attention_heads, "num_key_value_heads": t.num_key_value_heads,
                       "intermediate_size": t.intermediate_size, "vocab_size": t.vocab_size,
                       "tie_word_embeddings": False},
    }))
    tokenizer.save_pretrained(source)
    native = convert(source, tmp_path / "native")
    assert_length_embedding_zero(native / "model.safetensors")
    assert_length_embedding_zero(load_model(native))


def test_length_embedding_is_zero_after_loading_a_native_checkpoint_without_it(tiny, tmp_path):
    from safetensors.torch import load_file
    from transformers import AutoTokenizer, InternVLForConditionalGeneration

    from litevlp_train.presets import tiny_config

    torch.manual_seed(2)
    plain = InternVLForConditionalGeneration(tiny_config(AutoTokenizer.from_pretrained(tiny)))
    plain.save_pretrained(tmp_path / "hf")
    assert not any(k.startswith("moc_") for k in load_file(tmp_path / "hf" / "model.safetensors"))
    loaded = load_model(tmp_path / "hf")
    assert_length_embedding_zero(loaded)
    torch.testing.assert_close(loaded.lm_head.weight, plain.lm_head.weight, rtol=0, atol=0)  # the rest is loaded
    # A checkpoint that carries a trained embedding keeps it.
    with torch.no_grad():
        loaded.moc_length_embedding.embedding.weight[1:].normal_()
    loaded.save_pretrained(tmp_path / "trained")
    again = load_model(tmp_path / "trained")
    assert torch.equal(again.moc_length_embedding.embedding.weight, loaded.moc_length_embedding.embedding.weight)
