"""Random InternVL checkpoints of a chosen size, written offline: for training from scratch, tests and smoke runs
(`litevlp-train make-model`, and `make-tiny`, its smallest preset).

`make_model` puts together the parts of their own modules: a size (`presets`: `ModelSize`, `PRESETS`, the
InternVLConfig), a tokenizer trained on the prompt vocabulary (`tokenizer`) and InternVL's image processor
(`processor`); the ViT's position embeddings start as a fixed 2-D sine-cosine table.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from vimagen.writers import atomic_dir

from .presets import PRESETS, ModelSize, tiny_config
from .processor import image_processor, save_processor
from .tokenizer import TOKENIZER_STYLES, build_tokenizer, check_tokenizer_style, set_corpus, template_corpus

__all__ = ["TOKENIZER_STYLES", "make_model", "make_tiny"]  # TOKENIZER_STYLES: benchmarks/learn.py reads it here


def sincos_position_embeddings(grid: int, dim: int):
    """Fixed 2-D sine-cosine position embeddings (as MAE's ViT uses) for a grid x grid patch layout, with a zero row
    for the CLS token first: (1, grid * grid + 1, dim). Half the channels encode the row, half the column."""
    import torch

    quarter = dim // 4
    omega = 1.0 / (10000 ** (torch.arange(quarter, dtype=torch.float64) / max(quarter, 1)))
    coords = torch.arange(grid, dtype=torch.float64)
    rows, cols = torch.meshgrid(coords, coords, indexing="ij")

    def encode(pos):
        angles = pos.reshape(-1, 1) * omega.reshape(1, -1)
        return torch.cat([angles.sin(), angles.cos()], dim=1)

    table = torch.zeros(grid * grid + 1, dim, dtype=torch.float64)
    table[1:, : 4 * quarter] = torch.cat([encode(rows), encode(cols)], dim=1)
    return table.unsqueeze(0).float()


def make_model(
    out: str | Path,
    size: ModelSize = PRESETS["tiny"],
    data: str | Path | Iterable[str | Path] | None = None,
    seed: int = 0,
    tokenizer: str | None = None,
) -> Path:
    """Write a random checkpoint of `size` to `out` (via a temporary directory renamed at the end). `data`: the
    converted set(s) whose texts train the tokenizer; `tokenizer`: its style (`build_tokenizer`; default phrases
    when `data` is given, words otherwise)."""
    import torch
    from transformers import GenerationConfig

    from .model import LiteVLPForConditionalGeneration

    size.check()
    style = check_tokenizer_style(tokenizer or ("phrases" if data is not None else "words"))  # before the corpus
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} is a file; give a new directory as OUT")
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"{out} exists and is not empty; choose another OUT or remove it")
    sets = [] if data is None else [data] if isinstance(data, (str, Path)) else list(data)
    corpus = list(template_corpus()) + [text for d in sets for text in set_corpus(d)]
    tokenizer = build_tokenizer(corpus, vocab_size=size.vocab_size, style=style)
    config = tiny_config(tokenizer, size.image_size, size.hidden, size.layers, size.heads, size.vision_hidden,
                         size.vision_layers, size.downsample_ratio)
    torch.manual_seed(seed)  # the model's init draws from torch's generator; seeding makes the checkpoint repeatable
    model = LiteVLPForConditionalGeneration(config)
    # InternVL's ViT starts its position embeddings at zero (right for loading pretrained weights): trained from
    # scratch, its patches then carry no position at all and the model cannot learn where an object is. A random
    # checkpoint gets MAE's fixed 2-D sine-cosine table instead (still a trainable parameter).
    embeddings = model.model.vision_tower.embeddings
    if embeddings.position_embeddings is not None:
        grid = size.image_size // 14
        with torch.no_grad():
            embeddings.position_embeddings.copy_(sincos_position_embeddings(grid, config.vision_config.hidden_size))
    model.generation_config = GenerationConfig(
        eos_token_id=tokenizer.eos_token_id, pad_token_id=tokenizer.pad_token_id, do_sample=False
    )
    with atomic_dir(out) as tmp:  # an empty OUT made by the caller is replaced
        _save_quietly(model, tmp)
        save_processor(tmp, tokenizer, image_processor(size.image_size), config.image_seq_length)
    return out


def make_tiny(out: str | Path, data: str | Path | None = None, seed: int = 0, image_size: int = 56) -> Path:
    """The `tiny` preset (tests, smoke runs), at another tile size if asked."""
    from dataclasses import replace

    return make_model(out, replace(PRESETS["tiny"], image_size=image_size), data, seed)


def _save_quietly(model, path: Path) -> None:
    """save_pretrained without transformers' "Writing model shards" bar on stderr (a command's stderr is for errors)."""
    from transformers.utils import logging

    was = logging.is_progress_bar_enabled()
    logging.disable_progress_bar()
    try:
        model.save_pretrained(path)
    finally:
        if was:
            logging.enable_progress_bar()
