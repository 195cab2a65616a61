"""Export recorded episodes in the layout of VIMA's released data set (VIMA-Data on Hugging Face).

    <out>/<task>/<index:06d>/
        rgb_front/<t>.jpg, rgb_top/<t>.jpg  frames 0..T (H x W x 3 JPEG)
        obs.pkl         {"segm": {"front", "top"}: uint8 (T+1, 128, 256), "ee": int64 (T+1,)}
        action.pkl      {"pose0_position": float32 (T, 2), "pose0_rotation": (T, 4), "pose1_position": (T, 2),
                         "pose1_rotation": (T, 4)}
        trajectory.pkl  meta info + "prompt", "prompt_assets", "steps", "success", "failure"
    <out>/<task>/metadata.pkl  {"n_steps_min", "n_steps_max", "n_steps_mean", "seed_min", "seed_max"}

Pickles hold plain Python and numpy values only. Episodes are numbered per task in dataset order. The whole
export is built in a temporary directory and renamed when complete.

Layouts: "folders" is the tree above; "zip" is `<out>/vima.zip` holding the same files under `vima_v6/` (the
root of VIMA's released vima.zip, which LLaRA's split files name, e.g. "vima_v6/rotate/000000"), so LLaRA's
conversion notebook reads it as it reads VIMA's: entries `<root>/<task>/<index>/<file>` and
`<root>/<task>/metadata.pkl`, no directory entries. Pickles are deflated (segmentation stacks shrink ~50x),
JPEG frames stored as they are; entry times are fixed, so the same dataset gives the same zip bytes.
"""

from __future__ import annotations

import pickle
import zipfile
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa

from vimagen.sim.world import FIRST_OBJECT_ID, TABLE_ID
from vimagen.writers import atomic_dir

from .episodes import ConvertError, decode_png, read_episodes, shard_paths
from .export import image_file_bytes, write_file

VIEWS = ("front", "top")
LAYOUTS = ("zip", "folders", "both")
ZIP_NAME = "vima.zip"
ZIP_ROOT = "vima_v6"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
ACTION_KEYS = ("pose0_position", "pose0_rotation", "pose1_position", "pose1_rotation")
VIMA_EE = {"suction": 0, "spatula": 1}  # obs["ee"] values
ACTION_BOUNDS = {
    "low": np.array([0.25, -0.5], dtype=np.float32),
    "high": np.array([0.75, 0.5], dtype=np.float32),
}


def _chw(png: bytes) -> np.ndarray:
    return np.ascontiguousarray(decode_png(png).transpose(2, 0, 1))


# VIMA renders each prompt asset in a fresh simulation: an object asset holds the object alone (id 0, on white
# 255), a scene asset the plane (0), the table (1) and its objects from id 2 in the order listed.
ASSET_OBJECT_ID = 0
SCENE_FIRST_ID = 2
# VIMA's prompt_assets follow the order in which a task creates its placeholders: these tasks make the base (and
# the sweeps their bounds and constraint) before the object to move, whatever the prompt's order.
MADE_BEFORE_THE_DRAGGED = {
    "visual_manipulation": ("base_obj",), "novel_noun": ("base_obj",), "novel_adj": ("base_obj",),
    "novel_adj_and_noun": ("base_obj",), "sweep_without_exceeding": ("bounds", "constraint"),
    "sweep_without_touching": ("bounds", "constraint"),
}


def vima_asset_order(task: str, assets: list[dict]) -> list[dict]:
    """The prompt assets in VIMA's order: MADE_BEFORE_THE_DRAGGED moved just before the first dragged asset."""
    early = MADE_BEFORE_THE_DRAGGED.get(task, ())
    moved = [a for a in assets if a["name"] in early]
    rest = [a for a in assets if a["name"] not in early]
    at = next((i for i, a in enumerate(rest) if a["name"].startswith(("dragged_obj", "swept_obj"))), 0)
    return rest[:at] + sorted(moved, key=lambda a: early.index(a["name"])) + rest[at:]


def _asset(asset: dict) -> dict:
    """One prompt asset as VIMA stores it, the objects renumbered as VIMA's fresh simulation numbers them."""
    first = ASSET_OBJECT_ID if asset["type"] == "object" else SCENE_FIRST_ID
    new_id = {int(o["obj_id"]): first + k for k, o in enumerate(asset["objects"])}
    lut = np.arange(256, dtype=np.uint8)
    for old, new in new_id.items():
        lut[old] = new
    infos = [
        {"obj_id": new_id[int(o["obj_id"])], "obj_name": o["shape"], "obj_color": o["texture"]}
        for o in asset["objects"]
    ]
    return {
        "rgb": {v: _chw(asset[f"rgb_{v}"]["bytes"]) for v in VIEWS},
        "segm": {
            **{v: lut[decode_png(asset[f"segm_{v}"]["bytes"])] for v in VIEWS},
            # VIMA: one dict for an object placeholder, a list for a scene
            "obj_info": infos if asset["type"] == "scene" else infos[0],
        },
        "placeholder_type": asset["type"],
    }


def episode_files(row: dict, end_effector: str, ee_index: int) -> dict[str, bytes]:
    """The files of one episode folder, by relative name."""
    files: dict[str, bytes] = {}
    obs = row["observations"]
    for v in VIEWS:
        for t, o in enumerate(obs):
            files[f"rgb_{v}/{t}.jpg"] = image_file_bytes(o[f"rgb_{v}"]["bytes"], ".jpg")
    segm = {v: np.stack([decode_png(o[f"segm_{v}"]["bytes"]) for o in obs]) for v in VIEWS}
    files["obs.pkl"] = pickle.dumps({"segm": segm, "ee": np.full(len(obs), ee_index, dtype=np.int64)})
    actions = {
        k: np.array([a[k] for a in row["actions"]], dtype=np.float32).reshape(len(row["actions"]), -1)
        for k in ACTION_KEYS
    }
    files["action.pkl"] = pickle.dumps(actions)
    trajectory = {
        "end_effector_type": end_effector,
        "n_objects": len(row["objects"]),
        "difficulty": "easy",
        "views": list(VIEWS),
        "modalities": ["rgb", "segm"],
        "seed": int(row["seed"]),
        "action_bounds": {k: v.copy() for k, v in ACTION_BOUNDS.items()},
        # no arm is simulated, but its bodies' ids are held as in VIMA (UR5, then the end effector's bodies)
        "robot_components": list(range(TABLE_ID + 1, FIRST_OBJECT_ID[end_effector])),
        "obj_id_to_info": {
            int(o["obj_id"]): {"obj_name": o["shape"], "texture_name": o["texture"]} for o in row["objects"]
        },
        "prompt": row["prompt"],
        "prompt_assets": {a["name"]: _asset(a) for a in vima_asset_order(row["task"], row["prompt_assets"])},
        "steps": len(row["actions"]),
        "success": bool(row["success"]),
        "failure": not row["success"],
    }
    files["trajectory.pkl"] = pickle.dumps(trajectory)
    return files


class _Sink:
    """Where episode files go: the folder tree, the zip, or both."""

    def __init__(self, tmp: Path, layout: str):
        self.tmp = tmp
        self.folders = layout in ("folders", "both")
        self.zip = zipfile.ZipFile(tmp / ZIP_NAME, "w") if layout in ("zip", "both") else None

    def write(self, rel: str, data: bytes) -> None:
        if self.folders:
            write_file(self.tmp / rel, data)
        if self.zip is not None:
            info = zipfile.ZipInfo(f"{ZIP_ROOT}/{rel}", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_STORED if rel.endswith(".jpg") else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            self.zip.writestr(info, data)

    def close(self) -> None:
        if self.zip is not None:
            self.zip.close()


def export_vima(dataset: str | Path, out: str | Path, layout: str = "zip") -> int:
    """Write every episode of `dataset` to `out` (must not exist) in VIMA's layout; returns the count."""
    if layout not in LAYOUTS:
        raise ConvertError(f"unknown layout {layout!r}; choose one of {', '.join(LAYOUTS)}")
    shards = shard_paths(dataset)
    out = Path(out)
    if out.exists():
        raise ConvertError(f"export target {out} already exists; choose another --out or remove it")
    out = out.resolve()
    stats: dict[str, dict] = defaultdict(lambda: {"steps": [], "seeds": []})
    with atomic_dir(out) as tmp:
        sink = _Sink(tmp, layout)
        try:
            for shard in shards:
                try:
                    for ep in read_episodes(shard, full=True):
                        task = stats[ep.task]
                        folder = f"{ep.task}/{len(task['steps']):06d}"
                        for name, data in episode_files(ep.row, ep.end_effector, VIMA_EE[ep.end_effector]).items():
                            sink.write(f"{folder}/{name}", data)
                        task["steps"].append(len(ep.actions))
                        task["seeds"].append(ep.seed)
                except (ValueError, cv2.error, pa.ArrowException) as err:
                    if str(shard) in str(err):  # says which shard already
                        raise
                    raise ConvertError(f"{shard} is damaged ({str(err).splitlines()[0]}); run `vimagen validate` "
                                       f"on the dataset and generate that shard again") from None
            for name, task in stats.items():
                meta = {
                    "n_steps_min": int(min(task["steps"])),
                    "n_steps_max": int(max(task["steps"])),
                    "n_steps_mean": float(np.mean(task["steps"])),
                    "seed_min": int(min(task["seeds"])),
                    "seed_max": int(max(task["seeds"])),
                }
                sink.write(f"{name}/metadata.pkl", pickle.dumps(meta))
        finally:
            sink.close()
    return sum(len(t["steps"]) for t in stats.values())
