"""Episodes on disk: Parquet shards with Hugging Face `datasets` Features, written atomically.

`datasets.load_dataset("parquet", data_files=...)` restores every type (images decode to PIL images) because the
Features travel in the Parquet schema's metadata. Images are PNG bytes: RGB and segmentation are both lossless,
so segmentation ids and static image regions survive exactly (detectors and LiteVLP's MOC rely on that).
A shard is written to a temporary name and renamed when closed: on disk it is complete or absent.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from datasets import ClassLabel, Features, Image, List, Value

from vimagen import GENERATOR_VERSION
from vimagen.records import Action, Episode, ObjectInfo, Observation, Pose, PromptAsset
from vimagen.sim.effectors import END_EFFECTORS
from vimagen.writers import atomic_path, temp_name, write_json_atomic, write_text_atomic  # noqa: F401  (re-exported)

# No PNG row filter: the frames are flat-shaded renders, which deflate compresses better unfiltered, and libpng's
# adaptive choice among its five filters was most of the encoding time (issue 17: about 2x faster, 17 % smaller).
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 3, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
SHARD_PATTERN = "{task}-{partition}-{unit:05d}.parquet"


def _floats(n: int) -> List:
    return List(Value("float32"), length=n)


POSE = {"position": _floats(3), "rotation": _floats(4)}
VIEWS = {"rgb_front": Image(), "rgb_top": Image(), "segm_front": Image(), "segm_top": Image()}
OBJECT = {
    "obj_id": Value("int32"), "shape": Value("string"), "texture": Value("string"), "size": _floats(3),
    "role": Value("string"), "pose_before": POSE, "pose_after": POSE,
}
ASSET_OBJECT = {"obj_id": Value("int32"), "shape": Value("string"), "texture": Value("string")}
EPISODE_FEATURES = Features({
    "episode_id": Value("string"),
    "task": Value("string"),
    "partition": Value("string"),
    "seed": Value("int64"),
    "prompt": Value("string"),
    "prompt_assets": List({"name": Value("string"), "type": Value("string"), **VIEWS,
                           "objects": List(ASSET_OBJECT)}),
    "observations": List(VIEWS),
    "actions": List({"pose0_position": _floats(2), "pose0_rotation": _floats(4), "pose1_position": _floats(2),
                     "pose1_rotation": _floats(4), "obj_id": Value("int32")}),
    "end_effector": ClassLabel(names=list(END_EFFECTORS)),
    "objects": List(OBJECT),
    "success": Value("bool"),
    "task_info": Value("string"),  # JSON: what the task drew (angle, order, ...)
    "generator_version": Value("string"),
    "config": Value("string"),  # JSON: the generation options
})
SCHEMA = EPISODE_FEATURES.arrow_schema


def encode_png(image: np.ndarray) -> bytes:
    if image.ndim == 3:
        image = image[:, :, ::-1]  # cv2 writes BGR
    ok, buf = cv2.imencode(".png", image, PNG_PARAMS)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError("image bytes do not decode")
    return image[:, :, ::-1].copy() if image.ndim == 3 else image


def _views(obs: Observation) -> dict:
    """The observation's four images as PNG; a view it does not hold (None) is a null image."""
    return {k: None if getattr(obs, k) is None else {"bytes": encode_png(getattr(obs, k)), "path": None}
            for k in VIEWS}


def _pose(pose: Pose) -> dict:
    return {"position": list(pose.position), "rotation": list(pose.rotation)}


def _object(info: ObjectInfo) -> dict:
    return {"obj_id": info.obj_id, "shape": info.shape, "texture": info.texture, "size": list(info.size),
            "role": info.role, "pose_before": _pose(info.pose_before),
            "pose_after": _pose(info.pose_after or info.pose_before)}


def _asset(asset: PromptAsset) -> dict:
    return {"name": asset.name, "type": asset.type, **_views(asset.image),
            "objects": [{"obj_id": o.obj_id, "shape": o.shape, "texture": o.texture} for o in asset.objects]}


def _action(a: Action) -> dict:
    return {"pose0_position": list(a.pose0_position), "pose0_rotation": list(a.pose0_rotation),
            "pose1_position": list(a.pose1_position), "pose1_rotation": list(a.pose1_rotation), "obj_id": a.obj_id}


def episode_row(ep: Episode, config: dict) -> dict:
    """The episode as one row of plain Python values matching SCHEMA."""
    return {
        "episode_id": ep.episode_id, "task": ep.task, "partition": ep.partition, "seed": ep.seed,
        "prompt": ep.prompt, "prompt_assets": [_asset(a) for a in ep.prompt_assets],
        "observations": [_views(o) for o in ep.observations], "actions": [_action(a) for a in ep.actions],
        "end_effector": END_EFFECTORS.index(ep.end_effector), "objects": [_object(o) for o in ep.objects],
        "success": ep.success, "task_info": json.dumps(ep.task_info, sort_keys=True),
        "generator_version": GENERATOR_VERSION, "config": json.dumps(config, sort_keys=True),
    }


class ParquetShardWriter:
    """Context manager writing rows of `schema` to one Parquet shard; the file appears only when the block ends
    without error (temporary name, fsync, rename), so a shard on disk is complete or absent.

    Rows are flushed in row groups of `rows_per_group`, so memory stays bounded by one group.
    """

    def __init__(self, path: str | os.PathLike, schema: pa.Schema, rows_per_group: int):
        self.path = Path(path)
        self._place = atomic_path(self.path, fsync=True)  # yields temp_name(path); renames it when the block ends
        self.tmp = temp_name(self.path)
        self.schema = schema
        self.rows_per_group = rows_per_group
        self._rows: list[dict] = []
        self._writer: pq.ParquetWriter | None = None
        self.count = 0

    def __enter__(self):
        self.tmp = self._place.__enter__()
        try:
            self._writer = pq.ParquetWriter(self.tmp, self.schema, compression="zstd")
        except BaseException:  # a SIGTERM (or Ctrl-C) after the file was opened: `with` would not call __exit__
            self._place.__exit__(*sys.exc_info())  # removes it; the half-built writer closes onto the unlinked file
            raise
        return self

    def write_row(self, row: dict) -> None:
        self._rows.append(row)
        self.count += 1
        if len(self._rows) >= self.rows_per_group:
            self._flush()

    def _flush(self) -> None:
        if self._rows:
            self._writer.write_table(pa.Table.from_pylist(self._rows, schema=self.schema))
            self._rows = []

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._flush()
            self._writer.close()
        except BaseException:
            self._place.__exit__(*sys.exc_info())  # the temporary is removed; the error goes on
            raise
        self._place.__exit__(exc_type, exc, tb)  # fsync and rename when the block ended without error


class ShardWriter(ParquetShardWriter):
    """Episodes into one shard (see ParquetShardWriter)."""

    def __init__(self, path: str | os.PathLike, config: dict, rows_per_group: int = 16):
        super().__init__(path, SCHEMA, rows_per_group)
        self.config = config

    def write(self, episode: Episode) -> None:
        self.write_row(episode_row(episode, self.config))


def file_sha256(path: str | os.PathLike) -> str:
    """The hex SHA-256 of a file's bytes: what manifests record so a resume can tell a kept shard is intact."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


@dataclass(frozen=True)
class GenerationConfig:
    """Options that decide the episodes of a dataset (anything else, like worker counts, does not)."""

    tasks: tuple[str, ...]
    partition: str
    n: int
    seed: int
    generator_version: str = GENERATOR_VERSION
    image_format: str = "png"
    oracle_style: str = "vima"  # how the oracle shapes the recorded actions (vimagen.sim.tasks.base.ORACLE_STYLES)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["tasks"] = list(self.tasks)
        return d
