"""The tokenizer of a random checkpoint: byte-level BPE (any text encodes) trained with `tokenizers` on our prompt
vocabulary, the converters' templates, plus the texts of converted sets when given; digits always stay single tokens,
so every coordinate is written digit by digit, as LLM tokenizers do. Chat template: Hermes-2
(<|im_start|>role\\n...<|im_end|>), as InternVL2 uses; `convert_internvl2` gives it to an original checkpoint that
lacks one.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path

CHAT_TEMPLATE = (
    "{% for message in messages %}<|im_start|>{{ message['role'] }}\n"
    "{% if message['content'] is string %}{{ message['content'] }}"
    "{% else %}{% for part in message['content'] %}{% if part['type'] == 'image' %}<IMG_CONTEXT>\n"
    "{% elif part['type'] == 'text' %}{{ part['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n"
    "{% endfor %}{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
IMAGE_TOKENS = {  # InternVL's image markup, as the tokenizer's named special tokens (InternVLProcessor reads them)
    "start_image_token": "<img>",
    "end_image_token": "</img>",
    "context_image_token": "<IMG_CONTEXT>",
    "video_token": "<video>",
}
SPECIAL_TOKENS = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", *IMAGE_TOKENS.values()]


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
        extra_special_tokens=IMAGE_TOKENS,
    )
    tokenizer.chat_template = CHAT_TEMPLATE
    return tokenizer
