"""Checking a conversion: samples read back, coordinates lie in range, images decode, meta.json matches the
shards (list, sizes, hashes, counts), nothing a killed run left or a user added, exports complete."""

from __future__ import annotations

import hashlib
import json
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vimagen.generation.lock import is_busy
from vimagen.recorder import file_sha256
from vimagen.writers import TEMP_NAME

from .auxiliary import TEXT_ONLY_SETS
from .convert import EXPORT_DIRS, is_ours
from .episodes import ConvertError
from .export import internvl_conversations
from .formats import MAIN_FORMATS
from .geometry import BOX, HEIGHT, WIDTH
from .meta import KIND, ConversionMeta
from .parse import AnswerError, parse_answer
from .writer import SCHEMA

ACTION_SETS = set(MAIN_FORMATS) | {"act_pred"}
BOX_SETS = {"obj_det", "obj_loc", "scene_loc", "fut_pred"}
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
    elif not tokens and row["set"] not in TEXT_ONLY_SETS:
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
        boxes = BOX.findall(answer)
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
    """Every problem found in the conversion directory `path` (empty list: sound): meta.json against the shards
    (list, sizes, hashes, counts), every sample, what a killed run left, foreign shards, and the exports inside
    the conversion (listings and the image files they name). At most MAX_PROBLEMS sample problems are listed,
    then a count of the rest."""
    path = Path(path)
    try:
        meta = ConversionMeta.read(path)
    except ConvertError as err:
        return [str(err)]
    if meta is None:
        return [f"{path} has no meta.json with kind {KIND!r}"]
    if (path / "manifest.json").exists() and "options" not in meta.data:
        return [
            "meta.json: kind 'conversations' was edited: the directory holds a generated dataset (manifest.json, "
            "no conversion options); restore \"kind\": \"episodes\""
        ]
    problems = _check_directory(path, meta)
    names = meta.shards
    if names is None:
        problems.append("meta.json lists no shards (its \"shards\" entry is missing or edited)")
        names = sorted(p.name for p in path.glob("*.parquet"))
    problems += [
        f"{p.name}: not one of the conversion's shards (meta.json lists {len(names)}); remove it: `datasets` "
        f"would load it as samples"
        for p in sorted(path.glob("*.parquet"))
        if p.name not in names
    ]
    if meta.outputs_edited:
        problems.append("meta.json: its \"outputs\" record is not a mapping (edited)")
    found = _Found({target: [] for target in EXPORT_DIRS if (path / target).is_dir()})
    for name in names:
        found.listed = len(problems)
        problems += _check_shard(path / name, meta, found)
    if meta.complete:
        for key, value in found.counts().items():
            if meta.get(key) != value:
                problems.append(f"meta.json counts {key} {meta.get(key)}, the shards hold {value}")
        problems += _check_exports(path, meta, found.ids, found.exported)
    if found.extra:
        problems.append(f"... and {found.extra} more problems")
    return problems


@dataclass
class _Found:
    """What the shards hold, gathered as validate_converted reads them; `listed`: the problems listed before the
    shard being read (the list stops at MAX_PROBLEMS, `extra` counts the rest)."""

    exported: dict[str, list]  # per export inside the conversion, what it must list for each sample
    ids: list[str] = field(default_factory=list)
    sets: Counter = field(default_factory=Counter)
    tasks: Counter = field(default_factory=Counter)
    episodes: set[str] = field(default_factory=set)
    listed: int = 0
    extra: int = 0

    def add(self, row: dict) -> None:
        self.ids.append(row["id"])
        for target, digests in self.exported.items():
            digests.append(_entry_digest(target, row))
        self.sets[row["set"]] += 1
        self.tasks[row["task"]] += 1
        self.episodes.add(row["episode"])

    def counts(self) -> dict:
        """The counts meta.json gives a complete conversion."""
        return {"samples": len(self.ids), "episodes": len(self.episodes), "sets": dict(sorted(self.sets.items())),
                "tasks": dict(sorted(self.tasks.items()))}


def _check_directory(path: Path, meta: ConversionMeta) -> list[str]:
    """A running convert, what a killed one left, the card, and what convert did not write."""
    problems: list[str] = []
    again = "run the same `vimagen convert` again"
    if is_busy(path):
        problems.append(f"{path} is being written by a running vimagen convert; validate it when that run ends")
    else:
        problems += [
            f"{p.name}: temporary {'directory' if p.is_dir() else 'file'} left by an interrupted run; {again} "
            f"to remove it"
            for p in sorted(path.iterdir())
            if TEMP_NAME.fullmatch(p.name)
        ]
    if not meta.complete:
        problems.append(f"meta.json says the conversion is incomplete; {again}")
    elif "command" in meta.data and not (path / "README.md").is_file():  # `vimagen convert` writes both
        problems.append(f"README.md: the dataset card is missing; {again} to rewrite it")
    problems += [
        f"{p.name}: not written by vimagen convert; move it out of the conversion (`datasets` and the trainers "
        f"read the whole directory)"
        for p in sorted(path.iterdir())
        if not is_ours(p.name) or (p.name in EXPORT_DIRS and not p.is_dir()) or p.is_symlink()
    ]
    return problems


def _check_shard(shard: Path, meta: ConversionMeta, found: _Found) -> list[str]:
    """One listed shard: present, as recorded, of the conversations' schema, every sample sound."""
    again = "run the same `vimagen convert` again"
    name = shard.name
    if not shard.exists():
        return [f"shard {name} named in meta.json is missing; {again}"]
    problems = []
    if meta.outputs is not None and meta.complete:
        problems += _check_record(shard, meta.outputs.get(name), meta.inputs.get(name))
    try:
        f = pq.ParquetFile(shard)
        if not f.schema_arrow.remove_metadata().equals(SCHEMA.remove_metadata()):
            return [*problems, f"shard {name} is not a conversation shard (its columns differ)"]
        n = 0
        for batch in f.iter_batches(batch_size=256):
            for row in batch.to_pylist():
                n += 1
                found.add(row)
                for p in check_sample(row):
                    if found.listed + len(problems) < MAX_PROBLEMS:
                        problems.append(f"{name}: {row['id']}: {p}")
                    else:
                        found.extra += 1
        record = (meta.outputs or {}).get(name)
        if isinstance(record, dict) and record.get("samples") not in (None, n):
            problems.append(f"shard {name} holds {n} samples, meta.json's outputs say {record['samples']}")
    except (pa.ArrowException, OSError) as err:
        problems.append(f"shard {name} does not read ({err}); {again}")
    return problems


def _check_record(shard: Path, record, source_sha256: str | None) -> list[str]:
    """The shard against its size and SHA-256 in meta.json's "outputs", and the source shard's SHA-256 it records
    against the one in "inputs"."""
    if not isinstance(record, dict):
        return [f"shard {shard.name}: meta.json records no size and hash for it"]
    if record.get("source_sha256") != source_sha256:
        return [f"shard {shard.name}: meta.json's outputs give its source shard another SHA-256 than its inputs "
                f"(edited); run the same `vimagen convert` again: a resume converts it anew"]
    size = shard.stat().st_size
    if size != record.get("bytes"):
        return [
            f"shard {shard.name}: {size} bytes, meta.json recorded {record.get('bytes')}; a resume converts it again"
        ]
    if file_sha256(shard) != record.get("sha256"):
        return [f"shard {shard.name}: its SHA-256 is not the one meta.json recorded (the file changed); a resume "
                f"converts it again"]
    return []


def _entry_digest(target: str, row: dict) -> str | None:
    """What export `target` must list for sample `row` (its images and conversations), as a digest."""
    try:
        convs = row["conversations"] if target == "llara" else internvl_conversations(row)
    except ConvertError:  # image tokens out of order: check_sample reports it
        return None
    return _digest([im["path"] for im in row["images"]], convs)


def _digest(images: list[str], conversations: list[dict]) -> str:
    turns = [[c["from"], c["value"]] for c in conversations]
    return hashlib.sha256(json.dumps([images, turns]).encode()).hexdigest()


def _check_exports(path: Path, meta: ConversionMeta, ids: list[str], exported: dict[str, list]) -> list[str]:
    """The exports `convert --export` wrote into the conversion: their listing names every sample, in order, with
    the sample's own images and conversations; every image file it names exists, and nothing else is there."""
    out = []
    fix = "remove {0}/ and run the same `vimagen convert --export {0}` again"
    llara = path / "llara"
    if llara.is_dir():
        listing = llara / f"{meta.format}.json"
        try:
            entries = json.loads(listing.read_text())
            images = [(llara, p) for e in entries for p in e["image"]]
            out += _check_listing("llara", listing, [e["id"] for e in entries], images, ids)
            out += _check_entries("llara", listing, entries, exported.get("llara"), llara, images)
        except FileNotFoundError:
            out.append(f"llara/{listing.name}: missing; {fix.format('llara')}")
        except (ValueError, TypeError, KeyError) as err:
            out.append(f"llara/{listing.name}: unreadable ({type(err).__name__}: {err}); {fix.format('llara')}")
    internvl = path / "internvl"
    if internvl.is_dir():
        try:
            (entry,) = json.loads((internvl / "internvl_meta.json").read_text()).values()
            # this export's own files, also where the paths are absolute ones written before a move or copy
            root, annotation = _here(internvl, entry["root"]), _here(internvl, entry["annotation"])
            lines = [json.loads(line) for line in annotation.read_text().splitlines() if line.strip()]
            for e in lines:
                e["image"] = [e["image"]] if isinstance(e["image"], str) else e["image"]
            images = [(root, p) for e in lines for p in e["image"]]
            out += _check_listing("internvl", annotation, [e["id"] for e in lines], images, ids)
            out += _check_entries("internvl", annotation, lines, exported.get("internvl"), internvl, images,
                                  {"internvl_meta.json"})
            if entry.get("length") != len(ids):
                out.append(f"internvl/internvl_meta.json: length {entry.get('length')}, the conversion holds "
                           f"{len(ids)} samples; {fix.format('internvl')}")
        except FileNotFoundError as err:
            out.append(f"internvl: {Path(err.filename).name} is missing; {fix.format('internvl')}")
        except (ValueError, TypeError, KeyError) as err:
            out.append(f"internvl: its listing is unreadable ({type(err).__name__}: {err}); {fix.format('internvl')}")
    return out


def _here(export: Path, path: str) -> Path:
    """`path` of internvl_meta.json inside the export directory `export` (relative, or absolute: its last part)."""
    return export / (Path(path).name if Path(path).is_absolute() else path)


def _check_entries(target: str, listing: Path, entries: list[dict], digests: list | None, export: Path,
                   images: list[tuple[Path, str]], more: set[str] = frozenset()) -> list[str]:
    """Each listed entry against its sample (images and conversations, when the listing is complete), and every
    file of the export against what it must hold (the listing, `more`, the images it names)."""
    out = []
    fix = f"remove {target}/ and run the same `vimagen convert --export {target}` again"
    if digests is not None and len(digests) == len(entries):
        for entry, digest in zip(entries, digests):
            if _digest(entry["image"], entry["conversations"]) != digest:
                out.append(f"{target}/{listing.name}: sample {entry['id']} is not the conversion's (its images or "
                           f"conversations were edited); {fix}")
                break
    wanted = {listing.resolve(), *((export / name).resolve() for name in more),
              *((root / p).resolve() for root, p in images)}
    foreign = sorted(p for p in export.rglob("*") if (p.is_file() or p.is_symlink()) and p.resolve() not in wanted)
    if foreign:
        out.append(f"{target}: {foreign[0].relative_to(export)} is not part of the export"
                   f"{f' (and {len(foreign) - 1} more)' if len(foreign) > 1 else ''}; move it out or {fix}")
    return out


def _check_listing(target: str, listing: Path, listed: list[str], images: list[tuple[Path, str]],
                   ids: list[str]) -> list[str]:
    out = []
    fix = f"remove {target}/ and run the same `vimagen convert --export {target}` again"
    if listed != ids:
        out.append(f"{target}/{listing.name}: lists {len(listed)} samples, the conversion holds {len(ids)} (or "
                   f"another order); {fix}")
    missing = sorted({p for root, p in images if not (root / p).is_file()})
    if missing:
        out.append(f"{target}: {len(missing)} image files named in {listing.name} are missing (first: "
                   f"{missing[0]}); {fix}")
    return out
