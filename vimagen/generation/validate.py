"""Check a generated dataset: every shard against the schema, every episode's images and shape, the manifest
against the shards. Each problem is one line naming where it is; no problems means the dataset is sound.

A directory whose meta.json says `"kind": "conversations"` is a converted dataset: its checks are the converters'
(`converters.validate.validate_converted`).
"""
from __future__ import annotations

import json
from pathlib import Path

import pyarrow.parquet as pq
from datasets import Features

from vimagen.generation.generate import SEED_STRIDE, TEMP_GLOB, Job, WorkUnit, row_config
from vimagen.generation.manifest import META, Manifest, load_manifest
from vimagen.recorder import EPISODE_FEATURES, SCHEMA, VIEWS, decode_png
from vimagen.records import episode_id
from vimagen.sim.cameras import HEIGHT, WIDTH
from vimagen.sim.world import X_BOUNDS, Y_BOUNDS

MAX_PER_SHARD = 20  # problems listed per shard before "... and N more"
_EPS = 1e-6


def validate(path: str | Path) -> list[str]:
    """Every problem of the dataset at `path`, one line each (empty: valid)."""
    path = Path(path)
    if not path.is_dir():
        return [f"{path} is not a directory"]
    meta = _meta(path)
    if isinstance(meta, str):
        return [meta]
    if meta.get("kind") == "conversations":
        from converters.validate import validate_converted  # written with the converters; imported only here

        return list(validate_converted(path))
    problems: list[str] = []
    try:
        manifest = load_manifest(path)
    except ValueError as err:
        problems.append(str(err))
        manifest = None
    shards = sorted(path.glob("*.parquet"))
    if not shards and (manifest is None or manifest.units):
        problems.append(f"{path} holds no .parquet shards")
    problems += [f"{p.name}: temporary file left by an interrupted run; run the same command again to finish"
                 for p in sorted(path.glob(TEMP_GLOB))]
    planned = _planned(manifest, problems)
    config = None if manifest is None or not planned else row_config(manifest.job)
    seen: dict[str, str] = {}
    rows: dict[str, int] = {}
    for shard in shards:
        found = check_shard(shard, planned.get(shard.name), config, seen)
        rows[shard.name] = found[0]
        problems += found[1]
    if manifest is not None:
        problems += _check_manifest(path, manifest, planned, rows, meta)
    return problems


def _meta(path: Path) -> dict | str:
    file = path / META
    if not file.exists():
        return {}
    try:
        return json.loads(file.read_text())
    except json.JSONDecodeError as err:
        return f"{META}: not JSON ({err})"


def _planned(manifest: Manifest | None, problems: list[str]) -> dict[str, WorkUnit]:
    if manifest is None:
        return {}
    try:
        return {u.shard_name: u for u in Job.from_fingerprint(manifest.job).units()}
    except (KeyError, TypeError, ValueError) as err:
        problems.append(f"manifest.json: its job options are unusable ({err})")
        return {}


def _check_manifest(path: Path, manifest: Manifest, planned: dict[str, WorkUnit], rows: dict[str, int],
                    meta: dict) -> list[str]:
    out = []
    if planned and manifest.units_planned != len(planned):
        out.append(f"manifest.json: plans {manifest.units_planned} units but its options give {len(planned)}")
    for name, rec in sorted(manifest.units.items()):
        if planned and name not in planned:
            out.append(f"manifest.json: lists {name}, which its options do not plan")
        if name not in rows:
            out.append(f"{name}: listed in manifest.json but missing")
            continue
        if rows[name] != rec.episodes:
            out.append(f"{name}: holds {rows[name]} episodes, manifest.json says {rec.episodes}")
        if planned.get(name) and rec.episodes != planned[name].count:
            out.append(f"{name}: manifest.json records {rec.episodes} episodes, the plan wants "
                       f"{planned[name].count}")
        if (path / name).stat().st_size != rec.bytes:
            out.append(f"{name}: {(path / name).stat().st_size} bytes, manifest.json says {rec.bytes}")
    out += [f"{name}: not listed in manifest.json" for name in sorted(set(rows) - set(manifest.units))]
    if not manifest.complete:
        out.append(f"incomplete: {len(manifest.units)} of {manifest.units_planned} units done; run "
                   f"`{manifest.command}` again to finish it")
    elif meta and meta.get("episodes") != manifest.episodes:
        out.append(f"{META}: says {meta.get('episodes')} episodes, manifest.json {manifest.episodes}")
    return out


def check_shard(shard: Path, unit: WorkUnit | None, config: dict | None,
                seen: dict[str, str]) -> tuple[int, list[str]]:
    """(rows, problems) of one shard. `unit` is the planned unit it must hold; `seen` maps episode ids met so
    far to their shard (duplicates are problems)."""
    problems: list[str] = []
    try:
        pf = pq.ParquetFile(shard)
    except Exception as err:  # pyarrow raises several types for damaged files
        return 0, [f"{shard.name}: unreadable ({type(err).__name__}: {err})"]
    schema = pf.schema_arrow
    if not schema.remove_metadata().equals(SCHEMA.remove_metadata()):
        return pf.metadata.num_rows, [f"{shard.name}: schema differs from vimagen's episode schema"]
    try:
        if Features.from_arrow_schema(schema) != EPISODE_FEATURES:
            problems.append(f"{shard.name}: its `datasets` Features differ from EPISODE_FEATURES")
    except Exception as err:
        problems.append(f"{shard.name}: no readable `datasets` Features in its metadata ({err})")
    n = 0
    try:
        for batch in pf.iter_batches(batch_size=8):
            for row in batch.to_pylist():
                n += 1
                problems += [f"{shard.name}: {row.get('episode_id')}: {p}" for p in check_row(row, unit, config)]
                eid = row["episode_id"]
                if eid in seen:
                    problems.append(f"{shard.name}: {eid}: also in {seen[eid]}")
                seen[eid] = shard.name
    except Exception as err:
        problems.append(f"{shard.name}: unreadable after {n} rows ({type(err).__name__}: {err})")
    if len(problems) > MAX_PER_SHARD:
        problems = problems[:MAX_PER_SHARD] + [f"{shard.name}: ... and {len(problems) - MAX_PER_SHARD} more"]
    return n, problems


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
            if not (X_BOUNDS[0] - _EPS <= x <= X_BOUNDS[1] + _EPS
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
