"""Reading generated datasets: shards in order, episodes as plain rows, images decoded on demand, and a dataset
as the input of a conversion or export (`open_source`: complete, or explicitly allowed to be partial)."""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vimagen.generation.lock import is_busy
from vimagen.generation.manifest import MANIFEST, Manifest, load_manifest
from vimagen.recorder import decode_png, file_sha256


def parquet_files(path: Path) -> list[Path]:
    """The `*.parquet` regular files of directory `path`, sorted. Raises ValueError for anything else named like a
    shard (a FIFO would block every reader, a directory cannot be read)."""
    found = sorted(path.glob("*.parquet"))
    odd = [p for p in found if not p.is_file()]
    if odd:
        raise ValueError(f"{odd[0]} is not a regular file (a FIFO, device or directory named like a shard); "
                         "remove it from the dataset")
    return found


def shard_paths(dataset: str | Path) -> list[Path]:
    """The shards of a dataset directory (sorted), or the one shard given."""
    path = Path(dataset)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"dataset {path} does not exist; give a directory made by `vimagen generate`")
    shards = parquet_files(path)
    if not shards:
        raise FileNotFoundError(f"no .parquet shards in {path}; give a directory made by `vimagen generate`")
    return shards


def iter_episodes(dataset: str | Path, columns: list[str] | None = None, batch_size: int = 8) -> Iterator[dict]:
    """Every episode as a dict of plain Python values (images as {"bytes", "path"} dicts)."""
    for shard in shard_paths(dataset):
        for batch in pq.ParquetFile(shard).iter_batches(batch_size=batch_size, columns=columns):
            yield from batch.to_pylist()


class DamagedShard(ValueError):
    """A shard that Parquet cannot read (truncated, bit-flipped)."""


def load_episode(dataset: str | Path, index: int) -> dict:
    """Episode `index` of the dataset, counting in shard order."""
    if index < 0:
        raise IndexError(f"episode index must be >= 0 (got {index})")
    seen = 0
    for shard in shard_paths(dataset):
        try:
            f = pq.ParquetFile(shard)
            rows = f.metadata.num_rows
            if index < seen + rows:
                return f.read().slice(index - seen, 1).to_pylist()[0]
        except (pa.ArrowException, OSError) as err:  # a damaged data page reads as OSError
            raise DamagedShard(f"{shard} is damaged, not a readable Parquet shard ({err}); run `vimagen validate` "
                               f"on the dataset and regenerate the shard") from None
        seen += rows
    raise IndexError(f"episode {index} is out of range: the dataset holds {seen} episodes")


def find_episode(dataset: str | Path, task: str, seed: int, partition: str | None = None) -> int:
    """The shard-order index of the episode of `task` and `seed` (and `partition`, needed only when the dataset
    holds that task and seed in several partitions, as an evaluation run over L1-L4 does). Reads only the task,
    partition and seed columns. Raises IndexError (no such episode, or several) or DamagedShard."""
    found: list[tuple[int, str]] = []
    seeds: set[int] = set()
    seen = 0
    for shard in shard_paths(dataset):
        try:
            table = pq.ParquetFile(shard).read(columns=["task", "partition", "seed"])
        except (pa.ArrowException, OSError, KeyError) as err:
            raise DamagedShard(f"{shard} is damaged, not a readable episode shard ({err}); run `vimagen validate` "
                               f"on the dataset and regenerate the shard") from None
        for i, (t, p, s) in enumerate(zip(*(table.column(c).to_pylist() for c in ("task", "partition", "seed")))):
            if t == task:
                seeds.add(s)
                if s == seed and partition in (None, p):
                    found.append((seen + i, p))
        seen += table.num_rows
    where = f"{task} seed {seed}" + (f" in partition {partition}" if partition else "")
    if not found:
        if not seeds:
            raise IndexError(f"the dataset holds no episode of task {task!r}; `vimagen stats {dataset}` lists its "
                             f"tasks")
        near = sorted(seeds, key=lambda s: (abs(s - seed), s))[:3]
        raise IndexError(f"the dataset holds no episode of {where}; its seeds of {task} include "
                         f"{', '.join(map(str, sorted(near)))}")
    if len(found) > 1:
        raise IndexError(f"the dataset holds {where} in {len(found)} partitions ({', '.join(p for _, p in found)}); "
                         f"pick one with --partition")
    return found[0][0]


def image(cell: dict) -> np.ndarray:
    """Decode an image cell of a row (RGB HxWx3 or segmentation HxW, uint8)."""
    return decode_png(cell["bytes"])


@dataclass
class Source:
    """A generated dataset read by `convert` or `export`: the shards to read, with the SHA-256 of each, and what
    the dataset still lacks (`missing`, planned shards not generated yet; only with allow_partial)."""

    path: Path
    shards: list[Path]
    sha256: dict[str, str]
    manifest: Manifest | None = None
    missing: list[str] = field(default_factory=list)
    running: bool = False  # a generation was writing it when it was opened

    @property
    def complete(self) -> bool:
        return self.manifest is not None and self.manifest.complete and not self.missing and not self.running


def open_source(dataset: str | Path, allow_partial: bool = False) -> Source:
    """The dataset at `dataset` as an input. A directory must be a complete, intact output of `vimagen generate`
    (its manifest lists every planned shard and each shard has the recorded size and hash); with `allow_partial`
    an incomplete or running one gives the shards finished so far. A single shard file is taken as it is.

    Raises FileNotFoundError (no such dataset or no shards) or ValueError (one line naming what is missing)."""
    path = Path(dataset)
    shards = shard_paths(path)
    if path.is_file():
        return Source(path, shards, {path.name: file_sha256(path)})
    partial = ", or pass --allow-partial to use the shards it has"
    try:
        manifest = load_manifest(path)
    except ValueError as err:
        if not allow_partial:
            why = f"has no {MANIFEST}" if not (path / MANIFEST).exists() else f"has an unreadable {MANIFEST} ({err})"
            raise ValueError(f"dataset {path} {why}, so nothing says it is complete{partial}") from None
        return Source(path, shards, {s.name: file_sha256(s) for s in shards})
    source = Source(path, [], {}, manifest, manifest.missing(), is_busy(path))
    if not allow_partial and (source.running or not manifest.complete):
        done = f"{len(manifest.units)} of {manifest.units_planned} shards done"
        if source.running:
            raise ValueError(f"dataset {path} is still being generated ({done}); wait for `{manifest.command}` "
                             f"to end{partial}")
        if not source.missing:  # every shard its options plan is there: the count of planned shards was edited
            raise ValueError(f"dataset {path}: its {MANIFEST} plans {manifest.units_planned} shards but lists all "
                             f"{len(manifest.units)} that its options give (the file was edited); run "
                             f"`{manifest.command}` again to rewrite it")
        first = f"{source.missing[0]}{f' and {len(source.missing) - 1} more' if len(source.missing) > 1 else ''}"
        raise ValueError(f"dataset {path} is incomplete ({done}; missing {first}); finish it with "
                         f"`{manifest.command}`{partial}")
    for name, rec in sorted(manifest.units.items()):
        shard = path / name
        why = None
        if (wrong := rec.contradiction()) is not None:
            why = f"has a {MANIFEST} record that contradicts itself ({wrong}: the file was edited)"
        elif not shard.is_file():
            why = "is missing"
        elif shard.stat().st_size != rec.bytes:
            why = f"is damaged ({shard.stat().st_size} bytes, its manifest recorded {rec.bytes})"
        else:
            digest = file_sha256(shard)
            if rec.sha256 and digest != rec.sha256:
                why = "is damaged (its SHA-256 is not the one its manifest recorded)"
        if why is None:
            source.shards.append(shard)
            source.sha256[name] = digest
        elif allow_partial:
            source.missing.append(name)
        else:
            raise ValueError(f"dataset {path}: shard {name} {why}; run `{manifest.command}` again to regenerate "
                             f"it{partial}")
    if not source.shards:
        raise FileNotFoundError(f"dataset {path} has no finished shard yet; wait for `{manifest.command}`")
    return source
