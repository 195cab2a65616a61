"""Conversation shards: Parquet with `datasets` Features, written to a temporary name and renamed.

`datasets.load_dataset("parquet", data_files=...)` restores the types from the schema metadata: `images`
decode to PIL images, `conversations` is a list of {"from", "value"}. Image bytes are the recorded PNGs,
copied through; each image's `path` is the file name LLaRA's layout gives it (what the exports write).
"""

from __future__ import annotations

import os

from datasets import Features, Image, List, Value

from vimagen.recorder import ParquetShardWriter

from .samples import Sample

CONVERSATION_FEATURES = Features(
    {
        "id": Value("string"),
        "set": Value("string"),  # the format ("d-inbc", ...) or the auxiliary set ("obj_det", ...)
        "task": Value("string"),
        "partition": Value("string"),
        "episode": Value("string"),
        "step": Value("int32"),
        "images": List(Image()),
        "image_roles": List(Value("string")),
        "conversations": List({"from": Value("string"), "value": Value("string")}),
    }
)
SCHEMA = CONVERSATION_FEATURES.arrow_schema


def sample_row(s: Sample) -> dict:
    return {
        "id": s.id,
        "set": s.set,
        "task": s.task,
        "partition": s.partition,
        "episode": s.episode,
        "step": s.step,
        "images": [{"bytes": im.data, "path": im.path} for im in s.images],
        "image_roles": [im.role for im in s.images],
        "conversations": [{"from": "human", "value": s.human}, {"from": "gpt", "value": s.answer}],
    }


class SampleShardWriter(ParquetShardWriter):
    """Samples into one shard; the file appears only if the block ends without error (see ParquetShardWriter)."""

    def __init__(self, path: str | os.PathLike, rows_per_group: int = 512):
        super().__init__(path, SCHEMA, rows_per_group)

    def write(self, sample: Sample) -> None:
        self.write_row(sample_row(sample))
