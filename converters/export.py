"""Exports of a conversion to the layouts trainers read.

- llara: LLaRA's JSON list of {"id", "image": [paths], "conversations"} ("image" left out of a text-only sample, as
  LLaVA writes its text samples: its loader stacks the listed images) and the image files it names, relative
  to the export directory (LLaVA's --image_folder): "<episode>/rgb_front/<t>.jpg" for observations (JPEG, as
  VIMA stored its frames) and "<episode>/rgb_front/a_<name>.png" for prompt assets (PNG, as LLaRA unpacked
  them).
- internvl: InternVL's fine-tuning data: a meta JSON ({name: {"root", "annotation", "data_augment",
  "repeat_time", "length"}}), one JSONL line per sample with
  "<image>" placeholders (LLaRA's "<imageK>" tokens are rewritten; their order must be the images' order), and
  the same image files under images/. InternVL's `internvl_chat_finetune.py` opens "annotation" and joins "root"
  with each image as given, from its own working directory, so both paths are absolute by default; `relative`
  writes them relative to the meta file's directory, for an export that will be moved (and run from there).
The export is built in a temporary directory and renamed when complete; what a killed export left is removed
by the next export to the same place (and by `vimagen convert` for the exports inside a conversion).
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vimagen.recorder import file_sha256
from vimagen.writers import TEMP_NAME, atomic_dir, temp_glob

from .episodes import ConvertError
from .geometry import HEIGHT, WIDTH
from .meta import KIND, ConversionMeta

JPEG_QUALITY = 75  # PIL's default, with which VIMA saved its frames
EXPORTS = ("llara", "internvl")
_TOKEN = re.compile(r"<image(\d+)>")


def write_file(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def image_file_bytes(png: bytes, name: str) -> bytes:
    """The file content for `name`: the PNG itself, or a JPEG made from it for a .jpg name."""
    if not name.endswith(".jpg"):
        return png
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for {name}")
    return buf.tobytes()


def conversion_shards(conv: Path) -> tuple[ConversionMeta, list[Path]]:
    """meta and shards of a complete conversion directory. Raises ConvertError."""
    meta = ConversionMeta.read(conv) if conv.is_dir() else None
    if meta is None:
        raise ConvertError(
            f"{conv} is not a conversion (no meta.json with kind {KIND!r}); run `vimagen convert`"
        )
    if not meta.complete or meta.shards is None or meta.format is None:
        raise ConvertError(f"conversion {conv} is incomplete; run the same `vimagen convert` command again")
    shards = [conv / name for name in meta.shards]
    outputs = meta.outputs or {}
    for shard in shards:
        if not shard.is_file():
            raise ConvertError(
                f"conversion {conv} lacks its shard {shard.name}; run the same `vimagen convert` command again"
            )
        record = outputs.get(shard.name)
        if isinstance(record, dict) and (
            shard.stat().st_size != record.get("bytes") or file_sha256(shard) != record.get("sha256")
        ):
            raise ConvertError(
                f"conversion {conv}: shard {shard.name} changed since it was written (size or SHA-256); run the "
                "same `vimagen convert` command again to convert it anew"
            )
    return meta, shards


def remove_stale_temporaries(out: Path) -> None:
    """Remove the temporary directories `.<out>.tmp-<pid>` that killed exports to `out` left (their process is
    gone), so a failed export leaves nothing behind once it is run again."""
    for path in out.parent.glob(temp_glob(out.name)):
        temp = TEMP_NAME.fullmatch(path.name)
        if temp is None or _alive(int(temp["pid"])):
            continue
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def iter_rows(shards: list[Path]) -> Iterator[dict]:
    for shard in shards:
        try:
            for batch in pq.ParquetFile(shard).iter_batches(
                batch_size=256, columns=["id", "images", "conversations"]
            ):
                yield from batch.to_pylist()
        except (pa.ArrowException, OSError) as err:
            raise ConvertError(
                f"conversion shard {shard} does not read ({err}); run the same `vimagen convert` command again"
            ) from None


def internvl_conversations(row: dict) -> list[dict]:
    """LLaRA's "<imageK>" tokens as InternVL's "<image>"; they must appear in the images' order."""
    convs = []
    for turn in row["conversations"]:
        found = [int(k) for k in _TOKEN.findall(turn["value"])]
        if found and found != list(range(len(found))):
            raise ConvertError(f"sample {row['id']}: image tokens {found} are not in the images' order")
        convs.append({"from": turn["from"], "value": _TOKEN.sub("<image>", turn["value"])})
    return convs


def internvl_images(paths: list[str]) -> dict:
    """InternVL's image fields of a sample: one image with its size, several with their size lists, and none for a
    text-only sample (scene_loc), which its loader then reads as pure text, as its own text samples are written."""
    if not paths:
        return {}
    if len(paths) == 1:
        return {"image": paths[0], "width": WIDTH, "height": HEIGHT}
    return {"image": paths, "width_list": [WIDTH] * len(paths), "height_list": [HEIGHT] * len(paths)}


def export_conversion(conv: str | Path, out: str | Path, target: str, relative: bool = False) -> int:
    """Export conversion `conv` to directory `out` (must not exist) as `target`; returns the sample count.
    `relative`: internvl's meta paths relative to the meta file (default: absolute, where `out` will be)."""
    conv, out = Path(conv), Path(out)
    if target not in EXPORTS:
        raise ConvertError(f"unknown export {target!r}; choose one of {', '.join(EXPORTS)}")
    meta, shards = conversion_shards(conv)
    if out.exists():
        raise ConvertError(f"export target {out} already exists; choose another --out or remove it")
    out = out.resolve()
    if out.parent.is_dir():
        remove_stale_temporaries(out)
    name = f"vimagen_{meta.format}"
    n = 0
    with atomic_dir(out) as tmp:
        images_dir = tmp if target == "llara" else tmp / "images"
        written: set[str] = set()
        listing = tmp / (f"{meta.format}.json" if target == "llara" else f"{name}.jsonl")
        with open(listing, "w") as f:
            if target == "llara":
                f.write("[\n")
            for row in iter_rows(shards):
                paths = [im["path"] for im in row["images"]]
                for im in row["images"]:
                    if im["path"] not in written:
                        write_file(images_dir / im["path"], image_file_bytes(im["bytes"], im["path"]))
                        written.add(im["path"])
                if target == "llara":
                    images = {"image": paths} if paths else {}
                    entry = {"id": row["id"], **images, "conversations": row["conversations"]}
                    f.write((",\n" if n else "") + json.dumps(entry))
                else:
                    entry = {"id": row["id"], **internvl_images(paths), "conversations": internvl_conversations(row)}
                    f.write(json.dumps(entry) + "\n")
                n += 1
            if target == "llara":
                f.write("\n]\n")
        if target == "internvl":
            where = Path() if relative else out  # `out` is resolved: the place tmp is renamed to
            internvl_meta = {
                name: {
                    "root": f"{where / 'images'}/",
                    "annotation": str(where / listing.name),
                    "data_augment": False,
                    "repeat_time": 1,
                    "length": n,
                }
            }
            (tmp / "internvl_meta.json").write_text(json.dumps(internvl_meta, indent=2) + "\n")
    return n
