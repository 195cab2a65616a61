"""Join the outputs of one job split over machines (`--shard-index i --num-shards k`) into one dataset.

The inputs must be complete outputs of the same command, one for each shard index, each shard intact (the size
and SHA-256 its manifest recorded); the merged directory then equals what the command without the split makes in
one run: the same shards, byte for byte, and its manifest.
"""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from vimagen.generation.generate import finish, shard_intact
from vimagen.generation.job import Job
from vimagen.generation.lock import locked
from vimagen.generation.manifest import Manifest, differences, load_manifest
from vimagen.writers import atomic_path


def merge(out_dir: Path, inputs: list[Path]) -> Manifest:
    """Merge `inputs` into `out_dir` (absent or empty); ValueError (one line) naming what does not fit."""
    out_dir = Path(out_dir)
    if not inputs:
        raise ValueError("merge needs at least one input directory")
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise ValueError(f"output {out_dir} already exists; choose another OUT or remove it")
    manifests = []
    for path in map(Path, inputs):
        if not path.is_dir():
            raise ValueError(f"input {path} does not exist")
        m = load_manifest(path)
        if not m.complete:
            raise ValueError(f"input {path} is incomplete ({len(m.units)} of {m.units_planned} units); finish it "
                             f"with `{m.command}` first")
        for name, rec in sorted(m.units.items()):
            if not shard_intact(path / name, rec):
                raise ValueError(f"input {path}: shard {name} is missing or not the file its manifest recorded "
                                 f"(size or SHA-256); run `{m.command}` there again to regenerate it")
        manifests.append((path, m, Job.from_fingerprint(m.job)))
    first_path, _, first = manifests[0]
    by_index: dict[int, Path] = {}
    for path, _, job in manifests:
        if job.dataset_fingerprint() != first.dataset_fingerprint():
            why = "; ".join(differences(first.dataset_fingerprint(), job.dataset_fingerprint()))
            raise ValueError(f"input {path} comes from another command than {first_path} ({why})")
        if job.num_shards != first.num_shards:
            raise ValueError(f"input {path} is one of {job.num_shards} shards, {first_path} one of "
                             f"{first.num_shards}; merge the outputs of one split")
        if job.shard_index in by_index:
            raise ValueError(f"inputs {by_index[job.shard_index]} and {path} are both shard {job.shard_index}")
        by_index[job.shard_index] = path
    missing = sorted(set(range(first.num_shards)) - set(by_index))
    if missing:
        raise ValueError(f"shard index {', '.join(map(str, missing))} of {first.num_shards} is missing; "
                         f"give every shard's output")
    whole = first.whole()
    merged = Manifest(whole.fingerprint(), whole.command(), len(whole.units()),
                      wall_seconds=round(sum(m.wall_seconds for _, m, _ in manifests), 3))
    for _, m, _ in manifests:
        merged.units.update(m.units)
    lost = sorted({u.shard_name for u in whole.units()} - set(merged.units))
    if lost:
        raise ValueError(f"the inputs' manifests lack {len(lost)} planned shards (first: {lost[0]}); "
                         f"validate each input")
    out_dir.mkdir(parents=True, exist_ok=True)
    with locked(out_dir):
        for path, m, _ in manifests:
            for name in m.units:
                _place(path / name, out_dir / name)
        merged.save(out_dir)
        finish(out_dir, merged)
    return merged


def _place(src: Path, dst: Path) -> None:
    """Hard-link (same file system) or copy `src` to `dst`, atomically."""
    with atomic_path(dst) as tmp:
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)
