"""Random InternVL checkpoints of a chosen size, written offline: for training from scratch, tests and smoke runs.

`make_model` builds one from a `ModelSize` (the presets in `PRESETS`; `tiny` is what the tests use): a ViT and a
Qwen2 LLM of the same width, depth and heads, tiles of `image_size` pixels (image tokens per tile =
(image_size / 28)^2, each covering 28x28 pixels as in the full model). Tokenizer: byte-level BPE (any text encodes)
trained with `tokenizers` on our prompt vocabulary: the converters' templates, plus the texts of a converted set
when one is given (then merges may cross spaces, which keeps sequences short); digits always stay single tokens, so
every coordinate is written digit by digit, as LLM tokenizers do. Chat template: Hermes-2
(<|im_start|>role\\n...<|im_end|>), as InternVL2 uses; an image part of a message renders as `<IMG_CONTEXT>\\n`, as
InternVL's -hf templates render it (a server's request has the tag's newline in the template, not in its text).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}"
    "{% else %}{% for part in message['content'] %}{% if part['type'] == 'image' %}<IMG_CONTEXT>\n"
    "{% elif part['type'] == 'text' %}{{ part['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n"
    "{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
SPECIAL_TOKENS = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<img>", "</img>", "<IMG_CONTEXT>", "<video>"]
IMAGE_MEAN = [0.485, 0.456, 0.406]  # ImageNet statistics, as InternVL normalises
IMAGE_STD = [0.229, 0.224, 0.225]


def template_corpus() -> Iterator[str]:
    """Every string constant of the converters' templates (prompts, action formats, history prefixes)."""
    from converters import samples, templates

    def walk(value) -> Iterator[str]:
        if isinstance(value, str):
            yield value
        elif isinstance(value, dict):
            for v in value.values():
                yield from walk(v)
        elif isinstance(value, (list, tuple)):
            for v in value:
                yield from walk(v)

    for module in (templates, samples):
        for name, value in vars(module).items():
            if not name.startswith("_"):
                yield from walk(value)
    yield "Step 1: Pick up the <p>red block</p> at <b>(0.254, 0.609)</b>, rotate <r>[0]</r> degrees. 0123456789"
    yield "<|im_start|>system\n<|im_start|>user\n<|im_start|>assistant\n"  # the chat template's own words


def set_corpus(directory: str | Path) -> Iterator[str]:
    """The human and gpt texts of a converted set, read without its images."""
    import pyarrow.parquet as pq

    from .data import conversation_shards

    for shard in conversation_shards(directory):
        for batch in pq.ParquetFile(shard).iter_batches(columns=["conversations"], batch_size=256):
            for turns in batch.column("conversations").to_pylist():
                for turn in turns:
                    yield turn["value"]


TOKENIZER_STYLES = ("words", "phrases")


def check_tokenizer_style(style: str) -> str:
    if style not in TOKENIZER_STYLES:
        raise ValueError(f"unknown --tokenizer {style!r}; choose one of {', '.join(TOKENIZER_STYLES)}")
    return style


MARKUP = ("p", "b", "r", "d", "e", "scene", "task")  # LLaRA's tags: <p>name</p>, <b>box</b>, <r>[deg]</r>, ...


def build_tokenizer(corpus: Iterable[str], vocab_size: int = 1024, style: str = "words"):
    """Byte-level BPE; any text still encodes, byte by byte at worst. Digits are always single tokens.
    - "words": merges stay inside words (GPT-2's pre-split), and LLaRA's markup tags and the fixed action-format
      paragraphs are one token each. A word is then the same token wherever it stands: "paisley" in a prompt's
      name, in the answer's name and in an obj_loc question, which is what binding a name to an object needs.
    - "phrases": merges may cross spaces and punctuation (up to 16 characters). Short sequences, but one word
      becomes different tokens by its neighbours ("<p>yellow " / "<p>red" + " and green"; "stripe square")."""
    from tokenizers import AddedToken, Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import PreTrainedTokenizerFast

    phrases = check_tokenizer_style(style) == "phrases"
    tok = Tokenizer(models.BPE())
    # Digits split off first: a coordinate is its digits, so nearby values share tokens (0.344 ~ 0.348).
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.Digits(individual_digits=True), pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=not phrases)]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=SPECIAL_TOKENS,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
        max_token_length=16 if phrases else None,
    )
    tok.train_from_iterator(corpus, trainer)
    if not phrases:  # added after training: matched before the pre-split, so they stay whole
        from converters.templates import ACTION_FORMAT

        atoms = [f"<{t}>" for t in MARKUP] + [f"</{t}>" for t in MARKUP] + list(ACTION_FORMAT.values())
        tok.add_tokens([AddedToken(a, normalized=False) for a in atoms])
    tokenizer = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token="<|im_end|>",
        pad_token="<|endoftext|>",
        extra_special_tokens={
            "start_image_token": "<img>",
            "end_image_token": "</img>",
            "context_image_token": "<IMG_CONTEXT>",
            "video_token": "<video>",
        },
    )
    tokenizer.chat_template = CHAT_TEMPLATE
    return tokenizer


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
        if self.image_size < 28 or self.image_size % 28:
            raise ValueError(f"--image-size must be a positive multiple of 28 (got {self.image_size})")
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


def image_processor(image_size: int):
    from transformers.models.got_ocr2.image_processing_pil_got_ocr2 import GotOcr2ImageProcessorPil

    return GotOcr2ImageProcessorPil(
        size={"height": image_size, "width": image_size},
        crop_to_patches=False,
        min_patches=1,
        max_patches=12,
        image_mean=IMAGE_MEAN,
        image_std=IMAGE_STD,
    )


def save_processor(out: Path, tokenizer, processor, image_seq_length: int) -> None:
    """Tokenizer, image processor and processor_config.json (what `InternVLProcessor.from_pretrained` reads)."""
    tokenizer.save_pretrained(out)
    processor.save_pretrained(out)
    (out / "processor_config.json").write_text(
        json.dumps({"processor_class": "InternVLProcessor", "image_seq_length": image_seq_length}, indent=2) + "\n"
    )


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
    import shutil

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
    from vimagen.recorder import temp_name

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(out)  # hidden and this process's own: complete or absent, never a user's X.tmp
    try:
        tmp.mkdir()
        _save_quietly(model, tmp)
        save_processor(tmp, tokenizer, image_processor(size.image_size), config.image_seq_length)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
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
