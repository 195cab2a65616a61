"""Conversation Parquet sets -> InternVL training samples: chat text, image-token expansion, answer-only labels.

One preprocessing path (`ChatEncoder`) serves training and the `litevlp:` policy: the human turn's <imageK> tags
become the checkpoint's image placeholder, the checkpoint's own chat template renders the conversation, and each
placeholder expands to <img> + <IMG_CONTEXT> x (tokens per tile x tiles) + </img>. Images are resized to one
448x448 tile by default (256 tokens); `max_tiles` > 1 uses InternVL's dynamic tiling (tiles + thumbnail).

The sets are read through HF `datasets` (memory-mapped Arrow; images stay PNG bytes until a sample is asked for),
so a large set is never decoded at once. The collator owns padding, label masking and MOC's token dropping.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from . import moc
from .constants import IGNORE_INDEX

IMAGE_TAG = re.compile(r"<image(\d*)>")  # <imageK> (main sets) or <image> (aux sets, images in order)


class DataError(ValueError):
    """A conversation set or sample that cannot be used for training (the message names the fix)."""


@dataclass
class Encoded:
    """One sample, tokenised: ids with a mask of the answer tokens, and its images' tiles in prompt order."""

    input_ids: list[int]
    answer_mask: list[bool]
    images: list[torch.Tensor]  # per image: (tiles, 3, S, S), normalised pixels
    roles: list[str]
    grounding: list[tuple[int, int]] | None = None  # per image token: (texture, shape) classes (grounding.py)

    @property
    def pixel_values(self) -> torch.Tensor:
        return torch.cat(self.images) if self.images else torch.zeros(0)


class ChatEncoder:
    """The chat text and image expansion of one checkpoint (its tokenizer, chat template and image processor)."""

    def __init__(self, tokenizer, image_processor, image_seq_length: int, max_tiles: int = 1,
                 max_length: int | None = None):
        if max_tiles < 1:
            raise DataError(f"--max-tiles must be >= 1 (got {max_tiles})")
        if max_length is not None and max_length < 1:
            raise DataError(f"--max_seq_length must be >= 1 (got {max_length})")
        self.max_length = max_length  # tokens of a sample before MOC; longer ones are refused (`encode`)
        self.tokenizer = tokenizer
        self.image_processor = image_processor
        self.image_seq_length = image_seq_length
        self.max_tiles = max_tiles
        self.placeholder = tokenizer.context_image_token
        self.context_id = tokenizer.context_image_token_id
        self.start_id = tokenizer.start_image_token_id
        self.end_id = tokenizer.end_image_token_id

    @classmethod
    def from_pretrained(cls, path: str | Path, max_tiles: int = 1, max_length: int | None = None) -> ChatEncoder:
        """The encoder of a checkpoint; `max_length` defaults to its LLM's max_position_embeddings."""
        from transformers import AutoTokenizer

        tokenizer = AutoTokenizer.from_pretrained(path)
        return cls(tokenizer, load_image_processor(path), read_image_seq_length(path), max_tiles,
                   max_length or read_max_positions(path))

    def tiles(self, images: Sequence[Image.Image]) -> list[torch.Tensor]:
        """Each image as its tiles (tiles, 3, S, S)."""
        return tile_images(self.image_processor, images, self.max_tiles)

    def _ordered(self, human: str, images: Sequence, roles: Sequence[str]) -> tuple[str, list, list[str]]:
        """The text with each <imageK> replaced by the placeholder, and the images/roles in the order it refers to
        them."""
        refs = prompt_order(human, len(images))
        if self.placeholder in human:
            raise DataError(f"the human turn already holds the image placeholder {self.placeholder!r}")
        return IMAGE_TAG.sub(self.placeholder, human), [images[k] for k in refs], [roles[k] for k in refs]

    def _ids(self, text: str, tile_counts: Sequence[int], start: int) -> tuple[list[int], int]:
        """Token ids of a rendered piece, each placeholder expanded to its image's tiles; returns ids and the next
        image index."""
        ids: list[int] = []
        pieces = text.split(self.placeholder)
        for n, piece in enumerate(pieces):
            if piece:
                ids += self.tokenizer(piece, add_special_tokens=False)["input_ids"]
            if n < len(pieces) - 1:
                count = self.image_seq_length * tile_counts[start]
                ids += [self.start_id] + [self.context_id] * count + [self.end_id]
                start += 1
        return ids, start

    def _prompt(self, text: str) -> tuple[list[dict], str]:
        messages = [{"role": "user", "content": text}]
        return messages, self.tokenizer.apply_chat_template(messages, tokenize=False, add_generation_prompt=True)

    def _reply(self, messages: list[dict], prompt: str, answer: str) -> str:
        if self.placeholder in answer:
            raise DataError(f"an answer holds the image placeholder {self.placeholder!r}")
        full = self.tokenizer.apply_chat_template(messages + [{"role": "assistant", "content": answer}], tokenize=False)
        if not full.startswith(prompt):
            raise DataError("the checkpoint's chat template does not extend the prompt with the answer")
        # The answer and its end-of-turn token are learned; whitespace after the turn is not.
        return full[len(prompt):].rstrip()

    def encode(
        self, human: str, answer: str | None, images: Sequence, roles: Sequence[str], tiled: bool = False
    ) -> Encoded:
        """The chat of one human turn and (for training) its answer. With `answer=None`, the prompt up to the
        assistant's turn, as the policy feeds it to generation. `tiled`: `images` are already each image's tiles
        (`tiles`), in the sample's order."""
        text, ordered, roles = self._ordered(human, images, roles)
        tiles = list(ordered) if tiled else self.tiles(ordered)
        messages, prompt = self._prompt(text)
        ids, _ = self._ids(prompt, [t.shape[0] for t in tiles], 0)
        mask = [False] * len(ids)
        if answer is not None:
            reply_ids = self.tokenizer(self._reply(messages, prompt, answer), add_special_tokens=False)["input_ids"]
            ids += reply_ids
            mask += [True] * len(reply_ids)
        if self.max_length is not None and len(ids) > self.max_length:
            # Refused, never truncated: a cut sample would lose its answer or split an image's tokens.
            images = sum(t.shape[0] for t in tiles) * self.image_seq_length
            raise DataError(f"a sample of {len(ids)} tokens ({images} of them image tokens, counted before MOC) is "
                            f"over the limit of {self.max_length} (--max_seq_length; default the model's "
                            "max_position_embeddings); raise it, or convert with fewer images (--max-history) or "
                            "train with fewer --max_tiles")
        return Encoded(ids, mask, tiles, list(roles))

    def length(self, human: str, answer: str, n_images: int) -> int:
        """The token count `encode` gives a sample, from its text and image count alone (no image decoded): exact
        with one tile per image; with dynamic tiling each image is counted as one tile (lengths for grouping)."""
        text = IMAGE_TAG.sub(self.placeholder, human)
        messages, prompt = self._prompt(text)
        ids, _ = self._ids(prompt, [1] * n_images, 0)
        reply = self.tokenizer(self._reply(messages, prompt, answer), add_special_tokens=False)["input_ids"]
        return len(ids) + len(reply)


def load_image_processor(path: str | Path):
    """The checkpoint's own image processor (the class its preprocessor_config.json names, or the fast torchvision
    one where transformers picks it): training, the policy and `moc-stats --model` all read pixels through this."""
    from transformers import AutoImageProcessor

    return AutoImageProcessor.from_pretrained(path)


def tile_images(image_processor, images: Sequence[Image.Image], max_tiles: int = 1) -> list[torch.Tensor]:
    """Each image as its normalised tiles (tiles, 3, S, S): one tile, or InternVL's dynamic tiling (max_tiles > 1)."""
    if not images:
        return []
    out = image_processor(images=list(images), crop_to_patches=max_tiles > 1, max_patches=max_tiles,
                          return_tensors="pt")
    counts = [int(n) for n in out["num_patches"]]
    return list(torch.split(out["pixel_values"], counts))


def prompt_order(human: str, n_images: int) -> list[int]:
    """The image indices in the order the human turn's <imageK> (or <image>) tags show them (MOC compares in this
    order).
    Raises DataError when tags and images do not match one to one."""
    tags = IMAGE_TAG.findall(human)
    untagged = iter(range(len(tags)))
    refs = [int(k) if k else next(untagged) for k in tags]
    if sorted(refs) != list(range(n_images)):
        raise DataError(
            f"the human turn refers to images {refs} but the sample has {n_images}; "
            "each <imageK> tag must name one image exactly once (convert the set again)"
        )
    return refs


def read_image_seq_length(path: str | Path) -> int:
    """Image tokens per tile of a checkpoint: from its config (InternVLConfig.image_seq_length)."""
    config = Path(path) / "config.json"
    try:
        return int(json.loads(config.read_text())["image_seq_length"])
    except FileNotFoundError:
        raise DataError(f"{config} not found; give a native InternVL checkpoint directory") from None


def read_max_positions(path: str | Path) -> int | None:
    """The LLM's max_position_embeddings from a checkpoint's config (None where it has none)."""
    try:
        text = json.loads((Path(path) / "config.json").read_text()).get("text_config") or {}
    except (FileNotFoundError, ValueError, AttributeError):
        return None
    value = text.get("max_position_embeddings") if isinstance(text, dict) else None
    return int(value) if value else None


def decode_images(cells: Sequence) -> list[Image.Image]:
    """Image cells of a row (PIL images from `datasets`, or {"bytes", "path"} dicts) as RGB PIL images."""
    out = []
    for cell in cells:
        if isinstance(cell, dict):
            from vimagen.recorder import decode_png

            cell = Image.fromarray(np.asarray(decode_png(cell["bytes"])))
        out.append(cell.convert("RGB"))
    return out


def row_turns(row: dict) -> tuple[str, str]:
    """The (human, answer) of a conversation row. Raises DataError for other shapes."""
    turns = row["conversations"]
    if len(turns) != 2 or turns[0]["from"] != "human" or turns[1]["from"] != "gpt":
        raise DataError(f"sample {row.get('id')}: expected one human and one gpt turn, got {len(turns)} turns")
    return turns[0]["value"], turns[1]["value"]


def conversation_shards(directory: str | Path) -> list[Path]:
    """The Parquet shards of one converted set (checked against its meta.json)."""
    from converters.episodes import ConvertError
    from converters.meta import META, ConversionMeta

    path = Path(directory)
    try:
        meta = ConversionMeta.read(path)
    except ConvertError as err:
        raise DataError(str(err)) from None
    if meta is None:
        if not (path / META).is_file():
            raise DataError(f"{path / META} not found; give a directory made by `vimagen convert`")
        raise DataError(f"{path} is not a conversation set (its {META} is another kind); run `vimagen convert`")
    if not meta.complete:
        raise DataError(f"{path} is an unfinished conversion; run the same `vimagen convert` command again")
    shards = [path / name for name in meta.shards or []] or sorted(path.glob("*.parquet"))
    if not shards:
        raise DataError(f"{path} holds no shards; convert a dataset with episodes")
    return shards


def load_sets(directories: Sequence[str | Path], cache_dir: str | None = None):
    """Several converted sets as one memory-mapped `datasets.Dataset` (mixing by concatenation, like LLaRA's
    D-inBC + aux runs); images are decoded only when a row is read."""
    import datasets

    files = [str(s) for d in directories for s in conversation_shards(d)]
    ds = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=cache_dir)
    return ds.cast_column("images", datasets.List(datasets.Image(decode=False)))


def spread_over_tasks(rows, n: int) -> list[int]:
    """n samples with more than one image (where MOC has something to compare), taken from as many tasks as
    possible: the first such sample of each task in turn (what the benchmarks time)."""
    roles, tasks = rows["image_roles"], rows["task"]
    by_task: dict[str, list[int]] = {}
    for i in range(len(rows)):
        if len(roles[i]) > 1:
            by_task.setdefault(tasks[i], []).append(i)
    picks: list[int] = []
    while len(picks) < n and any(by_task.values()):
        for queue in by_task.values():
            if queue and len(picks) < n:
                picks.append(queue.pop(0))
    return picks


class TileCache:
    """Processed image tiles kept by a digest of their PNG bytes, up to `megabytes` counted with the keys (then
    images not yet kept are processed each time): the sets of a run show the same frames again and again (each
    epoch; a retry sample, obj_loc and D-inBC the same observation), and decoding and processing them was most of a
    step's data work (benchmarks/train_step.py). Each dataloader worker holds a cache of its own."""

    KEY_BYTES = 16  # a BLAKE2b digest: the key holds no copy of the PNG

    def __init__(self, megabytes: float):
        self.room = int(megabytes * 2**20)
        self.tiles: dict[bytes, torch.Tensor] = {}

    def __call__(self, encoder: ChatEncoder, cell: dict) -> torch.Tensor:
        key = hashlib.blake2b(cell["bytes"], digest_size=self.KEY_BYTES).digest()
        if (tiles := self.tiles.get(key)) is None:
            tiles = encoder.tiles(decode_images([cell]))[0]
            if tiles.nbytes + self.KEY_BYTES <= self.room:
                self.tiles[key] = tiles
                self.room -= tiles.nbytes + self.KEY_BYTES
        return tiles


class ConversationDataset(torch.utils.data.Dataset):
    """Map-style view of converted sets for the Trainer: each item is encoded when it is asked for; with
    `image_cache_mb`, the processed tiles of up to that many megabytes of images are kept (`TileCache`)."""

    def __init__(self, rows, encoder: ChatEncoder, grounding=None, image_cache_mb: float = 0):
        self.rows = rows
        self.encoder = encoder
        self.grounding = grounding  # a grounding.BoxIndex: image-token targets for described observations
        self.tile_cache = TileCache(image_cache_mb) if image_cache_mb > 0 else None

    def __len__(self) -> int:
        return len(self.rows)

    def __getitem__(self, index: int) -> Encoded:
        row = self.rows[int(index)]
        human, answer = row_turns(row)
        cells = row["images"]
        try:
            if self.tile_cache is not None and all(isinstance(c, dict) for c in cells):
                tiles = [self.tile_cache(self.encoder, c) for c in cells]
                encoded = self.encoder.encode(human, answer, tiles, row["image_roles"], tiled=True)
            else:
                encoded = self.encoder.encode(human, answer, decode_images(cells), row["image_roles"])
        except DataError as err:
            raise DataError(f"sample {row.get('id')}: {err}") from None
        if self.grounding is not None:
            from .grounding import sample_targets

            encoded.grounding = sample_targets(self.grounding, row.get("episode"), row.get("step"), encoded.roles,
                                               [t.shape[0] for t in encoded.images], self.encoder.image_seq_length)
        return encoded

    def lengths(self) -> list[int]:
        """Every sample's token count before MOC (`ChatEncoder.length`), read from the text columns only: what
        `--train_sampling_strategy group_by_length` groups by."""
        out: list[int] = []
        columns = self.rows.select_columns(["conversations", "image_roles"])
        for batch in columns.iter(batch_size=1024):
            for turns, roles in zip(batch["conversations"], batch["image_roles"]):
                human, answer = row_turns({"conversations": turns})
                out.append(self.encoder.length(human, answer, len(roles)))
        return out


@dataclass
class Collator:
    """Pads a batch (right), masks labels to the answers, and applies MOC: static image tokens leave the sequence
    (positions stay consecutive), `moc_keep`/`moc_lengths` tell the model which projected features to use."""

    pad_id: int
    context_id: int
    block: int
    moc: moc.MOCConfig
    image_seq_length: int
    padding_side: str = "right"

    def __call__(self, features: list[Encoded]) -> dict[str, torch.Tensor]:
        rows, labels, keeps, lengths, pixels = [], [], [], [], []
        for f in features:
            p = moc.plan(f.images, f.roles, self.block, self.moc)
            ids = torch.tensor(f.input_ids, dtype=torch.long)
            answer = torch.tensor(f.answer_mask, dtype=torch.bool)
            is_image = ids == self.context_id
            if int(is_image.sum()) != p.keep.numel():
                raise DataError(f"{int(is_image.sum())} image tokens in the text but {p.keep.numel()} in the images")
            stay = torch.ones_like(is_image)
            stay[is_image] = p.keep
            rows.append(ids[stay])
            labels.append(torch.where(answer[stay], ids[stay], IGNORE_INDEX))
            keeps.append(p.keep)
            lengths.append(p.lengths)
            if f.images:
                pixels.append(f.pixel_values)
        width = max(len(r) for r in rows)
        batch_ids = torch.full((len(rows), width), self.pad_id, dtype=torch.long)
        batch_labels = torch.full((len(rows), width), IGNORE_INDEX, dtype=torch.long)
        attention = torch.zeros((len(rows), width), dtype=torch.long)
        for i, (r, lab) in enumerate(zip(rows, labels)):
            span = slice(0, len(r)) if self.padding_side == "right" else slice(width - len(r), width)
            batch_ids[i, span], batch_labels[i, span], attention[i, span] = r, lab, 1
        out = {"input_ids": batch_ids, "attention_mask": attention, "labels": batch_labels}
        if pixels:
            out["pixel_values"] = torch.cat(pixels)
            out["moc_keep"] = torch.cat(keeps)
            out["moc_lengths"] = torch.cat(lengths)
        if any(f.grounding is not None for f in features):  # per image token, before MOC: the ViT sees them all
            out["grounding_labels"] = torch.tensor(
                [t for f, k in zip(features, keeps) for t in (f.grounding or [(IGNORE_INDEX, IGNORE_INDEX)] * k.numel())],
                dtype=torch.long)  # (image tokens, 2)
        return out


def make_collator(model, encoder: ChatEncoder, config: moc.MOCConfig, side: str = "right") -> Collator:
    """The collator of a model (its MOC block) and its encoder; `side` "left" pads prompts for generation."""
    return Collator(
        encoder.tokenizer.pad_token_id, encoder.context_id, model.moc_block, config, encoder.image_seq_length, side
    )
