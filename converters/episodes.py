"""Reading recorded episodes for conversion: only the columns a format needs, images left as PNG bytes.

A recorded dataset is a directory of Parquet shards (vimagen/recorder.py). Parquet stores every leaf column
apart, so reading `observations.list.element.rgb_front.bytes` alone skips the other three views entirely.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vimagen.dataset import shard_paths as dataset_shard_paths
from vimagen.records import Action


class ConvertError(ValueError):
    """A mistake in a conversion's input or options, reported as one line (exit code 2)."""


class DatasetError(ConvertError):
    """The input dataset is missing, unreadable or not what the command needs."""


@dataclass(frozen=True)
class ObjectName:
    obj_id: int
    shape: str
    texture: str

    @property
    def text(self) -> str:
        """LLaRA's object text: "<p>{texture} {shape}</p>"."""
        return f"<p>{self.texture} {self.shape}</p>"


@dataclass
class View:
    """One image of one view: PNG bytes of the rgb and of the segmentation (None when not read)."""

    rgb: bytes | None = None
    segm: bytes | None = None

    def segm_array(self) -> np.ndarray:
        if self.segm is None:
            raise RuntimeError("segmentation was not read for this conversion")
        return decode_png(self.segm)


@dataclass
class AssetRecord:
    name: str
    type: str  # "object" | "scene"
    objects: list[ObjectName]
    front: View


@dataclass
class EpisodeRecord:
    """What the converters use of one recorded episode (front view only unless asked)."""

    key: str  # the episode id, used as LLaRA's episode key
    task: str
    partition: str
    seed: int
    prompt: str
    end_effector: str
    objects: list[ObjectName]
    actions: list[Action]
    assets: list[AssetRecord]
    frames: list[View]  # front view of observations 0..T
    row: dict | None = None  # the full row, when every column was read

    def object(self, obj_id: int) -> ObjectName | None:
        for o in self.objects:
            if o.obj_id == obj_id:
                return o
        return None


def decode_png(data: bytes) -> np.ndarray:
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError("an image of the dataset does not decode as PNG")
    return image[:, :, ::-1].copy() if image.ndim == 3 else image


BASE_COLUMNS = [
    "episode_id",
    "task",
    "partition",
    "seed",
    "prompt",
    "end_effector",
    "objects.list.element.obj_id",
    "objects.list.element.shape",
    "objects.list.element.texture",
    "actions.list.element.pose0_position.list.element",
    "actions.list.element.pose0_rotation.list.element",
    "actions.list.element.pose1_position.list.element",
    "actions.list.element.pose1_rotation.list.element",
    "actions.list.element.obj_id",
    "prompt_assets.list.element.name",
    "prompt_assets.list.element.type",
    "prompt_assets.list.element.objects.list.element.obj_id",
    "prompt_assets.list.element.objects.list.element.shape",
    "prompt_assets.list.element.objects.list.element.texture",
    "observations.list.element.rgb_front.bytes",
]
ASSET_SEGM = "prompt_assets.list.element.segm_front.bytes"
ASSET_RGB = "prompt_assets.list.element.rgb_front.bytes"
FRAME_SEGM = "observations.list.element.segm_front.bytes"


def shard_paths(dataset: str | Path) -> list[Path]:
    """The Parquet shards of a dataset directory, sorted, or the one shard given."""
    try:
        return dataset_shard_paths(dataset)
    except FileNotFoundError as err:
        raise DatasetError(str(err)) from None


def open_shard(shard: Path) -> pq.ParquetFile:
    try:
        f = pq.ParquetFile(shard)
    except (pa.ArrowException, OSError) as err:
        raise DatasetError(f"{shard} is not a readable Parquet shard ({err}); regenerate it") from None
    names = {f.schema.column(i).path for i in range(len(f.schema))}
    missing = [c for c in BASE_COLUMNS if c not in names]
    if missing:
        raise DatasetError(f"{shard} is not an episode shard of `vimagen generate` (no column {missing[0]})")
    return f


def check_actions(shard: Path, command: str | None = None) -> None:
    """Refuse (DatasetError naming the episode) a shard whose actions hold a number that is not finite (NaN, inf):
    no answer can be written for it. `command` is the generation's own, named in the fix. Reads only the episode
    ids and actions."""
    try:
        table = pq.ParquetFile(shard).read(columns=["episode_id", "actions"])
    except (pa.ArrowException, OSError) as err:
        raise DatasetError(f"{shard} is not a readable Parquet shard ({err}); regenerate it") from None
    for eid, actions in zip(table.column("episode_id").to_pylist(), table.column("actions").to_pylist()):
        for i, action in enumerate(actions):
            for key in ("pose0_position", "pose1_position", "pose0_rotation", "pose1_rotation"):
                values = action.get(key) or []
                if not all(v is not None and math.isfinite(v) for v in values):
                    again = f"`{command}` again" if command else "the generate command again"
                    raise DatasetError(f"{shard.name}: episode {eid}: action {i} {key} {values} is not finite "
                                       f"(the shard is damaged); remove that shard and run {again} to "
                                       f"regenerate it")


def _end_effector_names(f: pq.ParquetFile) -> list[str]:
    meta = f.schema_arrow.metadata or {}
    try:
        features = json.loads(meta[b"huggingface"])["info"]["features"]
        return list(features["end_effector"]["names"])
    except (KeyError, ValueError, TypeError):
        raise DatasetError("episode shard lacks its Features metadata (end_effector names)") from None


def _view(cell: dict | None, key: str) -> bytes | None:
    if cell is None or cell.get(key) is None:
        return None
    return cell[key]["bytes"]


def read_episodes(
    shard: Path,
    *,
    asset_segm: bool = False,
    asset_rgb: bool = False,
    frame_segm: bool = False,
    full: bool = False,
    batch_size: int = 16,
) -> Iterator[EpisodeRecord]:
    """Episodes of one shard, reading only the columns asked for (`full`: every column, kept as `row`)."""
    f = open_shard(shard)
    ee_names = _end_effector_names(f)
    columns = (
        None
        if full
        else BASE_COLUMNS
        + [c for c, on in ((ASSET_SEGM, asset_segm), (ASSET_RGB, asset_rgb), (FRAME_SEGM, frame_segm)) if on]
    )
    try:
        batches = f.iter_batches(batch_size=batch_size, columns=columns)
        for batch in batches:
            for row in batch.to_pylist():
                yield _record(row, ee_names, full)
    except pa.ArrowException as err:
        raise DatasetError(f"{shard} is corrupt ({err}); regenerate it") from None


def _record(row: dict, ee_names: list[str], full: bool) -> EpisodeRecord:
    objects = [ObjectName(o["obj_id"], o["shape"], o["texture"]) for o in row["objects"]]
    actions = [Action.from_row(a) for a in row["actions"]]
    assets = [
        AssetRecord(
            a["name"],
            a["type"],
            [ObjectName(o["obj_id"], o["shape"], o["texture"]) for o in a["objects"]],
            View(_view(a, "rgb_front"), _view(a, "segm_front")),
        )
        for a in row["prompt_assets"]
    ]
    frames = [View(_view(o, "rgb_front"), _view(o, "segm_front")) for o in row["observations"]]
    if len(frames) != len(actions) + 1:
        raise DatasetError(
            f"episode {row['episode_id']} has {len(frames)} observations for {len(actions)} "
            "actions (expected one more observation than actions"
            + ("; an evaluation's record keeps no scene after its last action unless made with `vimagen eval "
               "--record full`)" if len(frames) == len(actions) else ")")
        )
    return EpisodeRecord(
        row["episode_id"],
        row["task"],
        row["partition"],
        row["seed"],
        row["prompt"],
        ee_names[row["end_effector"]],
        objects,
        actions,
        assets,
        frames,
        row if full else None,
    )
