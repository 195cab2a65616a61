"""The sizes of a random checkpoint: `ModelSize` (a ViT and a Qwen2 LLM of the same width, depth and heads unless told
otherwise, tiles of `image_size` pixels: (image_size / 28)^2 image tokens a tile, each covering 28x28 pixels as in
the full model), the named presets `make-model --preset` starts from, and the InternVLConfig of a size.
"""

from __future__ import annotations

from dataclasses import dataclass

from .constants import check_tile_size


@dataclass(frozen=True)
class ModelSize:
    """The shape of a random checkpoint: LLM width, depth and heads (KV heads: half the heads); the ViT has the same
    unless `vision_hidden` / `vision_layers` say otherwise (a small ViT under a larger LLM, as in InternVL2-1B)."""

    hidden: int = 64
    layers: int = 2
    heads: int = 4
    image_size: int = 56
    vocab_size: int = 1024
    vision_hidden: int | None = None
    vision_layers: int | None = None
    downsample_ratio: float = 0.5  # InternVL's pixel shuffle: 0.5 merges 2x2 patches into one LLM token; 1.0 keeps each

    def check(self) -> None:
        check_tile_size(self.image_size)
        for name in ("hidden", "layers", "heads", "vocab_size", "vision_hidden", "vision_layers"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1 (got {getattr(self, name)})")
        if self.hidden % self.heads or (self.hidden // self.heads) % 2:
            raise ValueError(f"--hidden {self.hidden} must be a multiple of 2 x --heads {self.heads} (even head size)")
        if self.heads % 2 and self.heads != 1:
            raise ValueError(f"--heads must be 1 or even (got {self.heads}): KV heads are half the heads")
        if self.downsample_ratio not in (0.5, 1.0):
            raise ValueError(f"--downsample-ratio must be 0.5 (InternVL's) or 1.0 (got {self.downsample_ratio})")
        if self.vision_hidden is not None and self.vision_hidden % self.heads:
            raise ValueError(f"--vision-hidden {self.vision_hidden} must be a multiple of --heads {self.heads}")


PRESETS = {
    "tiny": ModelSize(64, 2, 4, 56),  # tests and smoke runs
    "small": ModelSize(128, 4, 4, 112),  # the CPU learning loop (benchmarks/learn.py)
    "base": ModelSize(256, 6, 8, 224),  # a CPU hour or more; a GPU minute
    "large": ModelSize(512, 8, 8, 448),  # InternVL's tile size; for a GPU
}


def tiny_config(tokenizer, image_size: int = 56, hidden: int = 64, layers: int = 2, heads: int = 4,
                vision_hidden: int | None = None, vision_layers: int | None = None, downsample_ratio: float = 0.5):
    """An InternVLConfig of the given size (ViT like the Qwen2 unless told otherwise); tokens per tile from the tile
    size and the pixel shuffle's `downsample_ratio` (0.5: one token per 28x28 pixels; 1.0: per 14x14 patch)."""
    from transformers import InternVLConfig

    tokens_per_tile = int(image_size // 14 * downsample_ratio) ** 2
    vision_hidden = vision_hidden or hidden
    return InternVLConfig(
        vision_config=dict(
            hidden_size=vision_hidden,
            num_hidden_layers=vision_layers or layers,
            num_attention_heads=heads,
            intermediate_size=2 * vision_hidden,
            image_size=image_size,
            patch_size=14,
        ),
        text_config=dict(
            model_type="qwen2",
            hidden_size=hidden,
            num_hidden_layers=layers,
            num_attention_heads=heads,
            num_key_value_heads=max(1, heads // 2),
            intermediate_size=2 * hidden,
            vocab_size=len(tokenizer),
            max_position_embeddings=8192,
            tie_word_embeddings=False,
            eos_token_id=tokenizer.eos_token_id,
            pad_token_id=tokenizer.pad_token_id,
        ),
        image_token_id=tokenizer.context_image_token_id,
        image_seq_length=tokens_per_tile,
        downsample_ratio=downsample_ratio,
        tie_word_embeddings=False,  # InternVL2-1B's Qwen2-0.5B has untied embeddings
    )
