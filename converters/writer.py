"""Conversation shards: Parquet with `datasets` Features, written to a temporary name and renamed.

`datasets.load_dataset("parquet", data_files=...)` restores the types from the schema metadata: `images`
decode to PIL images, `conversations` is a list of {"from", "value"}. Image bytes are the recorded PNGs,
copied through; each image's `path` is the file name LLaRA's layout gives it (what the exports write).
"""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from datasets import Features, Image, List, Value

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


def temp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


class SampleShardWriter:
    """Context manager writing samples to one shard; the file appears only if the block ends without error."""

    def __init__(self, path: str | os.PathLike, rows_per_group: int = 512):
        self.path = Path(path)
        self.tmp = temp_name(self.path)
        self.rows_per_group = rows_per_group
        self._rows: list[dict] = []
        self._writer: pq.ParquetWriter | None = None
        self.count = 0

    def __enter__(self) -> SampleShardWriter:
        self._writer = pq.ParquetWriter(self.tmp, SCHEMA, compression="zstd")
        return self

    def write(self, sample: Sample) -> None:
        self._rows.append(sample_row(sample))
        self.count += 1
        if len(self._rows) >= self.rows_per_group:
            self._flush()

    def _flush(self) -> None:
        if self._rows:
            self._writer.write_table(pa.Table.from_pylist(self._rows, schema=SCHEMA))
            self._rows = []

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._flush()
            self._writer.close()
            if exc_type is None:
                with open(self.tmp, "rb") as f:
                    os.fsync(f.fileno())
                os.replace(self.tmp, self.path)
        finally:
            if self.tmp.exists():
                self.tmp.unlink()
