"""An original InternVL2 checkpoint (the remote-code layout: `vision_model`, `mlp1`, `language_model`) -> the native
transformers layout (`InternVLForConditionalGeneration`, the "-hf" checkpoints).

What maps to what (InternViT + MLP projector + Qwen2):
- vision_model.embeddings.{class_embedding, position_embedding, patch_embedding} -> model.vision_tower.embeddings.
  {cls_token, position_embeddings, patch_embeddings.projection}
- vision_model.encoder.layers.N.{attn.qkv (q, k, v stacked by rows), attn.proj, mlp.fc1, mlp.fc2, norm1, norm2, ls1,
  ls2} -> model.vision_tower.encoder.layer.N.{attention.q_proj/k_proj/v_proj, attention.projection_layer, mlp.fc1,
  mlp.fc2, layernorm_before, layernorm_after, lambda_1, lambda_2}
- mlp1.{0, 1, 3} (LayerNorm, Linear, GELU, Linear) -> model.multi_modal_projector.{layer_norm, linear_1, linear_2}
- language_model.model.* -> model.language_model.*; language_model.lm_head -> lm_head
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import torch

from vimagen.writers import atomic_dir

from .model import ModelError

VIT_LAYER = r"^vision_model\.encoder\.layers\.(\d+)\."
NATIVE_LAYER = r"model.vision_tower.encoder.layer.\1."
RENAMES = [
    (r"^vision_model\.embeddings\.class_embedding$", "model.vision_tower.embeddings.cls_token"),
    (r"^vision_model\.embeddings\.position_embedding$", "model.vision_tower.embeddings.position_embeddings"),
    (r"^vision_model\.embeddings\.patch_embedding\.", "model.vision_tower.embeddings.patch_embeddings.projection."),
    (VIT_LAYER + r"attn\.proj\.", NATIVE_LAYER + "attention.projection_layer."),
    (VIT_LAYER + r"attn\.q_norm\.", NATIVE_LAYER + "attention.q_norm."),
    (VIT_LAYER + r"attn\.k_norm\.", NATIVE_LAYER + "attention.k_norm."),
    (VIT_LAYER + r"mlp\.", NATIVE_LAYER + "mlp."),
    (VIT_LAYER + r"norm1\.", NATIVE_LAYER + "layernorm_before."),
    (VIT_LAYER + r"norm2\.", NATIVE_LAYER + "layernorm_after."),
    (VIT_LAYER + r"ls1$", NATIVE_LAYER + "lambda_1"),
    (VIT_LAYER + r"ls2$", NATIVE_LAYER + "lambda_2"),
    (r"^mlp1\.0\.", "model.multi_modal_projector.layer_norm."),
    (r"^mlp1\.1\.", "model.multi_modal_projector.linear_1."),
    (r"^mlp1\.3\.", "model.multi_modal_projector.linear_2."),
    (r"^language_model\.model\.", "model.language_model."),
    (r"^language_model\.lm_head\.", "lm_head."),
]
QKV = re.compile(r"^vision_model\.encoder\.layers\.(\d+)\.attn\.qkv\.(weight|bias)$")


def convert_state_dict(original: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Rename (and split the fused qkv of) every tensor. Raises ModelError for a key of no known place."""
    out: dict[str, torch.Tensor] = {}
    for key, value in original.items():
        qkv = QKV.match(key)
        if qkv:
            prefix = f"model.vision_tower.encoder.layer.{qkv.group(1)}.attention."
            for name, part in zip(("q_proj", "k_proj", "v_proj"), value.chunk(3, dim=0)):
                out[f"{prefix}{name}.{qkv.group(2)}"] = part.contiguous()
            continue
        for pattern, replacement in RENAMES:
            new, n = re.subn(pattern, replacement, key)
            if n:
                out[new] = value
                break
        else:
            raise ModelError(f"original checkpoint key {key!r} has no place in the native layout")
    return out


def native_config(original: dict, tokenizer):
    """The native InternVLConfig of an original config.json (vision_config, llm_config, downsample_ratio)."""
    from transformers import InternVLConfig

    vision, llm = original["vision_config"], dict(original["llm_config"])
    if not str(llm.get("model_type", "")).startswith("qwen2"):
        raise ModelError(f"LLM {llm.get('model_type')!r}: only the Qwen2 LLMs of InternVL2-1B/-2B... map here")
    image_size = original.get("force_image_size") or vision["image_size"]
    tokens = int((image_size // vision["patch_size"]) ** 2 * original.get("downsample_ratio", 0.5) ** 2)
    keep = ("hidden_size", "num_hidden_layers", "num_attention_heads", "num_key_value_heads", "intermediate_size",
            "vocab_size", "max_position_embeddings", "rope_theta", "rms_norm_eps", "hidden_act", "sliding_window",
            "use_sliding_window", "max_window_layers", "tie_word_embeddings", "bos_token_id", "eos_token_id")
    text = {k: llm[k] for k in keep if k in llm}
    return InternVLConfig(
        vision_config=dict(
            hidden_size=vision["hidden_size"],
            num_hidden_layers=vision["num_hidden_layers"],
            num_attention_heads=vision["num_attention_heads"],
            intermediate_size=vision["intermediate_size"],
            image_size=image_size,
            patch_size=vision["patch_size"],
            attention_bias=bool(vision.get("qkv_bias", True)),
            use_qk_norm=bool(vision.get("qk_normalization", False)),
            norm_type=vision.get("norm_type", "layer_norm"),
            layer_norm_eps=vision.get("layer_norm_eps", 1e-6),
            hidden_act=vision.get("hidden_act", "gelu"),
        ),
        text_config=dict(model_type="qwen2", **text),
        image_token_id=tokenizer.convert_tokens_to_ids("<IMG_CONTEXT>"),
        image_seq_length=tokens,
        downsample_ratio=original.get("downsample_ratio", 0.5),
        vision_feature_layer=original.get("select_layer", -1),
        tie_word_embeddings=bool(llm.get("tie_word_embeddings", False)),
    )


def read_state_dict(source: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    files = sorted(source.glob("*.safetensors"))
    if files:
        state: dict[str, torch.Tensor] = {}
        for f in files:
            state.update(load_file(f))
        return state
    bins = sorted(source.glob("pytorch_model*.bin"))
    if not bins:
        raise ModelError(f"{source} holds no *.safetensors or pytorch_model*.bin weights")
    state = {}
    for f in bins:
        state.update(torch.load(f, map_location="cpu", weights_only=True))
    return state


def convert(source: str | Path, out: str | Path) -> Path:
    """Write the native checkpoint of `source` to `out` (complete or absent: `writers.atomic_dir`)."""
    from transformers import AutoTokenizer

    from .model import LiteVLPForConditionalGeneration
    from .processor import image_processor, save_processor
    from .tokenizer import CHAT_TEMPLATE, IMAGE_TOKENS

    source, out = Path(source), Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists; choose another OUT or remove it")
    try:
        original = json.loads((source / "config.json").read_text())
    except (FileNotFoundError, NotADirectoryError):
        raise ModelError(f"{source}/config.json not found; give an InternVL2 checkpoint directory") from None
    except ValueError as err:
        raise ModelError(f"{source}/config.json is not JSON ({err}); restore the checkpoint's config.json") from None
    if original.get("model_type") != "internvl_chat":
        raise ModelError(f"{source} is a {original.get('model_type')!r} checkpoint, not an original InternVL2 one")
    tokenizer = AutoTokenizer.from_pretrained(source, extra_special_tokens=IMAGE_TOKENS)
    if "<IMG_CONTEXT>" not in tokenizer.get_vocab():
        raise ModelError(f"the tokenizer of {source} has no <IMG_CONTEXT> token; is it an InternVL2 checkpoint?")
    if tokenizer.chat_template is None:
        tokenizer.chat_template = CHAT_TEMPLATE  # InternVL2's "Hermes-2" template
    config = native_config(original, tokenizer)
    model = LiteVLPForConditionalGeneration(config)
    state = convert_state_dict(read_state_dict(source))
    missing, unexpected = model.load_state_dict(state, strict=False)
    missing = [k for k in missing if not k.startswith("moc_length_embedding")]
    if missing or unexpected:
        raise ModelError(f"weights do not fit the native model: missing {missing[:3]}, unexpected {unexpected[:3]}")
    processor = image_processor(config.vision_config.image_size[0], original.get("min_dynamic_patch", 1),
                                original.get("max_dynamic_patch", 12))
    with atomic_dir(out) as tmp:
        model.save_pretrained(tmp)
        save_processor(tmp, tokenizer, processor, config.image_seq_length)
    return out
