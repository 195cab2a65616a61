"""Check a generated dataset: every shard against the schema, every episode's images and shape, and meta.json,
the manifest and the shards against each other (counts, seeds, failures, sizes and hashes). Each problem is one
line naming where it is; no problems means the dataset is sound.

A directory whose meta.json says `"kind": "conversations"` is a converted dataset: its checks are the converters'
(`converters.validate.validate_converted`).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq
from datasets import Features

from vimagen.generation.generate import foreign_entries, is_temporary, summary
from vimagen.generation.job import SEED_STRIDE, Job, WorkUnit, row_config
from vimagen.generation.lock import is_busy
from vimagen.generation.manifest import CARD, MANIFEST, META, Manifest, UnitRecord, differing, load_manifest, short
from vimagen.recorder import EPISODE_FEATURES, SCHEMA, VIEWS, decode_png, file_sha256
from vimagen.records import episode_id
from vimagen.sim.cameras import HEIGHT, WIDTH
from vimagen.sim.world import X_BOUNDS, Y_BOUNDS

MAX_PER_SHARD = 20  # problems listed per shard before "... and N more"
_EPS = 1e-6


def validate(path: str | Path, replay: int = 0) -> list[str]:
    """Every problem of the dataset at `path`, one line each (empty: valid). `replay` shards (spread over the
    dataset) are also generated again from their seeds and compared byte for byte (vimagen.generation.replay)."""
    path = Path(path)
    if not path.is_dir():
        return [f"{path} is not a directory"]
    problems: list[str] = []
    meta = _meta(path)
    if isinstance(meta, str):
        if not (path / MANIFEST).exists():  # nothing says what the directory is: a conversion, perhaps
            return [f"{meta.split(';')[0]}; with no {MANIFEST} either, nothing says what {path} holds: convert or "
                    f"generate it again"]
        problems.append(meta)
        meta = None
    kind = meta.get("kind") if meta is not None else None
    if kind == "conversations":
        from converters.validate import validate_converted  # written with the converters; imported only here

        return list(validate_converted(path))
    if meta is not None and kind == "episodes" and not (path / MANIFEST).exists() and "options" in meta:
        return [f"{META}: kind 'episodes' was edited: the directory holds a conversion (conversion options, no "
                f"{MANIFEST}); restore \"kind\": \"conversations\""]
    if meta is not None and kind != "episodes":
        problems.append(f"{META}: kind {kind!r} is neither 'episodes' (a generated dataset) nor 'conversations' "
                        f"(a conversion); it was edited: restore it")
    try:
        manifest = load_manifest(path)
    except ValueError as err:
        problems.append(str(err))
        manifest = None
    shards = sorted(p for p in path.glob("*.parquet") if p.is_file())
    problems += [f"{p.name}: not a regular file (a FIFO, device or directory named like a shard); remove it"
                 for p in sorted(path.glob("*.parquet")) if not p.is_file()]
    if not shards and (manifest is None or manifest.units):
        problems.append(f"{path} holds no .parquet shards")
    busy = is_busy(path)
    if busy:
        problems.append(f"{path} is being written by a running vimagen generate; validate it when that run ends")
    foreign = set(foreign_entries(path, manifest))
    problems += [f"{p.name}: not written by vimagen; move it out of the dataset (a resume refuses a directory "
                 f"holding it)" for p in sorted(foreign) if p.suffix != ".parquet" and not p.is_symlink()]
    problems += [f"{p.name}: a symbolic link, not a file vimagen wrote (a resume refuses it); replace it by a copy "
                 f"of the file it points to, or remove it and run the generate command again to regenerate it"
                 for p in sorted(foreign) if p.is_symlink()]
    if not busy:
        problems += [f"{p.name}: temporary file left by an interrupted run; run the same command again to finish"
                     for p in sorted(path.iterdir()) if is_temporary(p.name) and p not in foreign]
    planned = _planned(manifest, problems)
    config = None if manifest is None or not planned else row_config(manifest.job)
    seen: dict[str, str] = {}
    found: dict[str, ShardCheck] = {}
    for shard in shards:
        found[shard.name] = check_shard(shard, planned.get(shard.name), config, seen)
        problems += found[shard.name].problems
    if manifest is not None:
        problems += _check_manifest(path, manifest, planned, found)
        if manifest.complete and not busy:
            problems += _check_meta(path, manifest, meta)
        if replay and planned and not busy:
            from vimagen.generation.replay import replay_problems

            problems += replay_problems(path, Job.from_fingerprint(manifest.job), replay)
    return problems


def _meta(path: Path) -> dict | str | None:
    file = path / META
    if not file.exists():
        return None
    try:
        meta = json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        return f"{META}: not JSON ({err}); run the generate command again to rewrite it"
    if not isinstance(meta, dict):
        return f"{META}: not a JSON object; run the generate command again to rewrite it"
    return meta


def _planned(manifest: Manifest | None, problems: list[str]) -> dict[str, WorkUnit]:
    if manifest is None:
        return {}
    try:
        return {u.shard_name: u for u in Job.from_fingerprint(manifest.job).units()}
    except (KeyError, TypeError, ValueError) as err:
        problems.append(f"manifest.json: its job options are unusable ({err})")
        return {}


def _check_manifest(path: Path, manifest: Manifest, planned: dict[str, WorkUnit],
                    found: dict[str, ShardCheck]) -> list[str]:
    out = []
    if planned and manifest.units_planned != len(planned):
        out.append(f"manifest.json: plans {manifest.units_planned} units but its options give {len(planned)}")
    if planned and manifest.command != Job.from_fingerprint(manifest.job).command():
        out.append(f"manifest.json: command {manifest.command!r} is not the one its options give")
    for name, rec in sorted(manifest.units.items()):
        unit = planned.get(name)
        if planned and unit is None:
            out.append(f"manifest.json: lists {name}, which its options do not plan")
        if unit is not None:
            want = (name, unit.task, unit.partition, unit.unit, unit.first_seed)
            for key, got, wanted in zip(("shard", "task", "partition", "unit", "first_seed"),
                                        (rec.shard, rec.task, rec.partition, rec.unit, rec.first_seed), want):
                if got != wanted:
                    out.append(f"{name}: manifest.json records {key} {got!r}, its options give {wanted!r}")
            if rec.episodes != unit.count:
                out.append(f"{name}: manifest.json records {rec.episodes} episodes, the plan wants {unit.count}")
        if name not in found:
            out.append(f"{name}: listed in manifest.json but missing")
            continue
        shard = found[name]
        if shard.rows != rec.episodes:
            out.append(f"{name}: holds {shard.rows} episodes, manifest.json says {rec.episodes}")
        if shard.actions != rec.actions:
            out.append(f"{name}: holds {shard.actions} actions, manifest.json says {rec.actions}")
        out += _check_seeds(name, rec, shard.seeds)
        size = (path / name).stat().st_size
        if size != rec.bytes:
            out.append(f"{name}: {size} bytes, manifest.json says {rec.bytes}")
        elif rec.sha256 and file_sha256(path / name) != rec.sha256:
            out.append(f"{name}: its SHA-256 is not the one manifest.json recorded (the file changed since it "
                       f"was written); a resume regenerates it")
    out += [f"{name}: not listed in manifest.json" for name in sorted(set(found) - set(manifest.units))]
    if not manifest.complete:
        out.append(f"incomplete: {len(manifest.units)} of {manifest.units_planned} units done; run "
                   f"`{manifest.command}` again to finish it")
    written = _written_complete(path)
    if written is not None and written != manifest.complete:
        out.append(f"manifest.json: says \"complete\": {json.dumps(written)} but lists {len(manifest.units)} of "
                   f"{manifest.units_planned} planned units (the file was edited); run `{manifest.command}` again "
                   f"to rewrite it")
    return out


def _written_complete(path: Path):
    """The "complete" flag as manifest.json holds it (the manifest computes its own from its units)."""
    try:
        return json.loads((path / MANIFEST).read_text()).get("complete")
    except (OSError, ValueError, AttributeError):
        return None


def _check_seeds(name: str, rec: UnitRecord, seeds: list[int]) -> list[str]:
    """A unit tries seeds first_seed, first_seed + 1, ... and stops at its last success: every seed of that
    block is either one recorded episode or one listed failure."""
    failed = [f.seed for f in rec.failures]
    block = range(rec.first_seed, rec.first_seed + rec.seeds_tried)
    if rec.seeds_tried != len(seeds) + len(failed):
        return [f"{name}: manifest.json says {rec.seeds_tried} seeds tried, but the shard's {len(seeds)} "
                f"episodes and its {len(failed)} listed failures make {len(seeds) + len(failed)}"]
    if sorted(seeds + failed) != list(block) or (seeds and max(seeds) != block[-1]):
        return [f"{name}: its episodes' seeds and manifest.json's failures do not cover the seeds "
                f"{rec.first_seed}..{rec.first_seed + rec.seeds_tried - 1} once each, ending in a success"]
    return []


def _check_meta(path: Path, manifest: Manifest, meta: dict | None) -> list[str]:
    """meta.json and the card of a complete dataset: meta.json is exactly what the manifest gives."""
    again = f"run `{manifest.command}` again to rewrite it"
    out = [] if (path / CARD).exists() else [f"{CARD}: the dataset card is missing; {again}"]
    if meta is None:
        return out + [f"{META} is missing; {again}"]
    for key, want, got in differing(summary(manifest), meta):
        if key != "kind":  # reported above
            out.append(f"{META}: {key} is {short(got)}, manifest.json gives {short(want)}; {again}")
    return out


@dataclass
class ShardCheck:
    """What validate read from one shard: its rows, their seeds and action count, and its problems."""

    rows: int = 0
    seeds: list[int] = field(default_factory=list)
    actions: int = 0
    problems: list[str] = field(default_factory=list)


def check_shard(shard: Path, unit: WorkUnit | None, config: dict | None, seen: dict[str, str]) -> ShardCheck:
    """Read and check one shard. `unit` is the planned unit it must hold; `seen` maps episode ids met so far to
    their shard (duplicates are problems)."""
    found = ShardCheck()
    problems = found.problems
    try:
        pf = pq.ParquetFile(shard)
    except Exception as err:  # pyarrow raises several types for damaged files
        problems.append(f"{shard.name}: unreadable ({type(err).__name__}: {err})")
        return found
    schema = pf.schema_arrow
    if not schema.remove_metadata().equals(SCHEMA.remove_metadata()):
        found.rows = pf.metadata.num_rows
        problems.append(f"{shard.name}: schema differs from vimagen's episode schema")
        return found
    try:
        if Features.from_arrow_schema(schema) != EPISODE_FEATURES:
            problems.append(f"{shard.name}: its `datasets` Features differ from EPISODE_FEATURES")
    except Exception as err:
        problems.append(f"{shard.name}: no readable `datasets` Features in its metadata ({err})")
    try:
        for batch in pf.iter_batches(batch_size=8):
            for row in batch.to_pylist():
                found.rows += 1
                found.seeds.append(row["seed"])
                found.actions += len(row["actions"])
                problems += [f"{shard.name}: {row.get('episode_id')}: {p}" for p in check_row(row, unit, config)]
                eid = row["episode_id"]
                if eid in seen:
                    problems.append(f"{shard.name}: {eid}: also in {seen[eid]}")
                seen[eid] = shard.name
    except Exception as err:
        problems.append(f"{shard.name}: unreadable after {found.rows} rows ({type(err).__name__}: {err})")
    if len(problems) > MAX_PER_SHARD:
        found.problems = problems[:MAX_PER_SHARD] + [f"{shard.name}: ... and {len(problems) - MAX_PER_SHARD} more"]
    return found


def check_row(row: dict, unit: WorkUnit | None, config: dict | None) -> list[str]:
    out = []
    if row["episode_id"] != episode_id(row["task"], row["partition"], row["seed"]):
        out.append(f"episode_id does not match task {row['task']}, partition {row['partition']}, "
                   f"seed {row['seed']}")
    if unit is not None:
        if (row["task"], row["partition"]) != (unit.task, unit.partition):
            out.append(f"task {row['task']}/{row['partition']} in the shard of {unit.task}/{unit.partition}")
        if not unit.first_seed <= row["seed"] < unit.first_seed + SEED_STRIDE:
            out.append(f"seed {row['seed']} is outside its unit's block {unit.first_seed}..")
    if config is not None and json.loads(row["config"]) != config:
        out.append("config column differs from manifest.json's options")
    if config is not None and row["generator_version"] != config.get("generator_version"):
        out.append(f"generator_version {row['generator_version']!r} is not the {config.get('generator_version')!r} "
                   f"of manifest.json's options (the shard was edited); remove the shard and run the generate "
                   f"command again to regenerate it")
    if not row["success"]:
        out.append("recorded episode is not a success")
    obs, actions = row["observations"], row["actions"]
    if len(obs) != len(actions) + 1:
        out.append(f"{len(obs)} observations for {len(actions)} actions (want T+1 for T)")
    for i, o in enumerate(obs):
        out += [f"observation {i} {p}" for p in _views(o)]
    for asset in row["prompt_assets"]:
        out += [f"prompt asset {asset['name']} {p}" for p in _views(asset)]
        if "{" + asset["name"] + "}" not in row["prompt"]:
            out.append(f"prompt asset {asset['name']} has no placeholder in the prompt")
    ids = {o["obj_id"] for o in row["objects"]}
    for i, a in enumerate(actions):
        for pose in ("pose0_position", "pose1_position"):
            x, y = a[pose]
            if not (math.isfinite(x) and math.isfinite(y)):
                out.append(f"action {i} {pose} ({x}, {y}) is not a finite number")
            elif not (X_BOUNDS[0] - _EPS <= x <= X_BOUNDS[1] + _EPS
                    and Y_BOUNDS[0] - _EPS <= y <= Y_BOUNDS[1] + _EPS):
                out.append(f"action {i} {pose} ({x:.3f}, {y:.3f}) is outside the workspace")
        if a["obj_id"] != -1 and a["obj_id"] not in ids:
            out.append(f"action {i} moves obj_id {a['obj_id']}, which is not among the episode's objects")
    return out


def _views(cell: dict) -> list[str]:
    out = []
    for view in VIEWS:
        data = (cell.get(view) or {}).get("bytes")
        try:
            image = decode_png(data) if data else None
        except ValueError:
            image = None
        if image is None:
            out.append(f"{view} does not decode")
            continue
        want = (HEIGHT, WIDTH, 3) if view.startswith("rgb") else (HEIGHT, WIDTH)
        if image.shape != want:
            out.append(f"{view} is {'x'.join(map(str, image.shape))}, want {'x'.join(map(str, want))}")
    return out
