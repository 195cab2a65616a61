"""Checking a conversion: samples read back, coordinates lie in range, images decode, counts match meta."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .convert import KIND, read_meta
from .episodes import ConvertError
from .geometry import HEIGHT, WIDTH
from .parse import AnswerError, parse_answer
from .samples import MAIN_FORMATS

ACTION_SETS = set(MAIN_FORMATS) | {"act_pred"}
BOX_SETS = {"obj_det", "obj_loc", "fut_pred"}
_BOX = re.compile(r"<b>\((.+?), (.+?)\), \{(.+?), (.+?)\}</b>")
_DELTA = re.compile(r"<d>\((.+?), (.+?)\)</d>")
_DISTANCE = re.compile(r"<e>(.+?)</e>")
_TOKEN = re.compile(r"<image(\d*)>")
_STEP = re.compile(r"^Step (\d+): ", re.MULTILINE)
MAX_PROBLEMS = 50


def _numbers(texts, lo: float, hi: float) -> str | None:
    try:
        values = [float(t) for t in texts]
    except ValueError:
        return f"unreadable numbers {texts}"
    bad = [v for v in values if not lo <= v <= hi]
    return f"value {bad[0]} outside [{lo}, {hi}]" if bad else None


def check_sample(row: dict) -> list[str]:
    """Problems of one sample row (empty when it is sound)."""
    problems = []
    convs = row["conversations"]
    if [c["from"] for c in convs] != ["human", "gpt"]:
        return ["conversation is not one human turn and one gpt turn"]
    human, answer = convs[0]["value"], convs[1]["value"]
    tokens = _TOKEN.findall(human)
    n_images = len(row["images"])
    if tokens and tokens[0] != "" and sorted(int(t) for t in tokens) != list(range(n_images)):
        problems.append(f"image tokens {tokens} do not match its {n_images} images")
    elif tokens and tokens[0] == "" and len(tokens) != n_images:
        problems.append(f"{len(tokens)} <image> tokens for {n_images} images")
    elif not tokens:
        problems.append("no image token in the question")
    if len(row["image_roles"]) != n_images:
        problems.append("image_roles and images differ in length")
    kind = row["set"]
    if kind in ACTION_SETS:
        try:
            steps = parse_answer(answer)
        except AnswerError as err:
            return problems + [str(err)]
        for s in steps:
            bad = _numbers([*s.pick, *s.place], 0.0, 1.0) or _numbers([s.rotation], -359, 359)
            if bad:
                problems.append(f"answer: {bad}")
                break
        numbers = [int(n) for n in _STEP.findall(answer)]
        if kind != "act_pred" and numbers != list(range(row["step"] + 1, row["step"] + 1 + len(numbers))):
            problems.append(f"answer steps {numbers} do not start at step {row['step'] + 1} and count up")
        if kind != "act_pred" and len(numbers) != len(steps):
            problems.append(f"answer has {len(numbers)} 'Step n:' lines but {len(steps)} readable actions")
    elif kind in BOX_SETS:
        boxes = _BOX.findall(answer)
        if not boxes and kind != "obj_det":
            problems.append("answer holds no box <b>(x, y), {w, h}</b>")
        for box in boxes:
            bad = _numbers(box, 0.0, 1.0)
            if bad:
                problems.append(f"box: {bad}")
                break
    elif kind in ("spa_rel", "tmp_rel"):
        delta, dist = _DELTA.findall(answer), _DISTANCE.findall(answer)
        if len(delta) != 1 or len(dist) != 1:
            problems.append("answer lacks its <d>(dx, dy)</d> and <e>d</e>")
        else:
            bad = _numbers(delta[0], -2.0, 2.0) or _numbers(dist, -3.0, 3.0)
            if bad:
                problems.append(f"distance: {bad}")
    else:
        problems.append(f"unknown set {kind!r}")
    for im in row["images"]:
        image = cv2.imdecode(np.frombuffer(im["bytes"] or b"", np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            problems.append(f"image {im['path']} does not decode")
        elif image.shape[:2] != (HEIGHT, WIDTH):
            problems.append(f"image {im['path']} is {image.shape[1]}x{image.shape[0]}, not {WIDTH}x{HEIGHT}")
    return problems


def validate_converted(path: str | Path) -> list[str]:
    """Every problem found in the conversion directory `path` (empty list: sound). At most MAX_PROBLEMS sample
    problems are listed, then a count of the rest."""
    path = Path(path)
    try:
        meta = read_meta(path / "meta.json")
    except ConvertError as err:
        return [str(err)]
    if meta is None or meta.get("kind") != KIND:
        return [f"{path} has no meta.json with kind {KIND!r}"]
    problems: list[str] = []
    if not meta.get("complete"):
        problems.append("meta.json says the conversion is incomplete; run the same `vimagen convert` again")
    shards = [path / name for name in meta.get("shards", [])] or sorted(path.glob("*.parquet"))
    total, extra, sets = 0, 0, {}
    for shard in shards:
        if not shard.exists():
            problems.append(f"shard {shard.name} named in meta.json is missing")
            continue
        try:
            f = pq.ParquetFile(shard)
            for batch in f.iter_batches(batch_size=256):
                for row in batch.to_pylist():
                    total += 1
                    sets[row["set"]] = sets.get(row["set"], 0) + 1
                    for p in check_sample(row):
                        if len(problems) < MAX_PROBLEMS:
                            problems.append(f"{shard.name}: {row['id']}: {p}")
                        else:
                            extra += 1
        except (pa.ArrowException, OSError) as err:
            problems.append(f"shard {shard.name} does not read ({err})")
    if meta.get("complete") and meta.get("samples") != total:
        problems.append(f"meta.json counts {meta.get('samples')} samples, the shards hold {total}")
    if meta.get("complete") and meta.get("sets") not in (None, dict(sorted(sets.items()))):
        problems.append(f"meta.json set counts {meta.get('sets')} differ from the shards' {sets}")
    if extra:
        problems.append(f"... and {extra} more problems")
    return problems
