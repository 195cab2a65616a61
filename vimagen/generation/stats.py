"""What a generated dataset holds: episodes and actions per task and partition, oracle successes and failures,
sizes.

Counts of episodes and actions come from the shards themselves; seeds tried and failures (which leave no row) come
from the manifest.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from vimagen.dataset import parquet_files
from vimagen.generation.manifest import Manifest, load_manifest


@dataclass
class GroupStats:
    """One (task, partition) of a dataset."""

    task: str
    partition: str
    episodes: int = 0
    actions: int = 0
    shards: int = 0
    bytes: int = 0
    seeds_tried: int = 0
    failures: int = 0
    reasons: Counter = field(default_factory=Counter)

    @property
    def success_rate(self) -> float | None:
        """Oracle success over the seeds tried (None without a manifest)."""
        return self.episodes / self.seeds_tried if self.seeds_tried else None


@dataclass
class DatasetStats:
    path: Path
    groups: list[GroupStats]
    manifest: Manifest | None

    def total(self) -> GroupStats:
        t = GroupStats("all", "")
        for g in self.groups:
            for name in ("episodes", "actions", "shards", "bytes", "seeds_tried", "failures"):
                setattr(t, name, getattr(t, name) + getattr(g, name))
            t.reasons.update(g.reasons)
        return t


def dataset_stats(path: str | Path) -> DatasetStats:
    """Stats of a dataset directory; FileNotFoundError if it does not exist, ValueError naming an unreadable
    shard."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"dataset {path} does not exist")
    try:
        manifest = load_manifest(path)
    except ValueError:
        manifest = None
    groups: dict[tuple[str, str], GroupStats] = {}
    for shard in parquet_files(path):
        try:
            table = pq.ParquetFile(shard).read(columns=["task", "partition", "actions"])
        except (pa.ArrowException, OSError) as err:
            raise ValueError(f"{shard} is not a readable episode shard ({str(err).splitlines()[0]}); run "
                             f"`vimagen validate {path}` and generate the dataset's missing shards again") from None
        lengths = pc.list_value_length(table["actions"]).to_pylist()
        seen = set()
        for task, partition, n in zip(table["task"].to_pylist(), table["partition"].to_pylist(), lengths):
            g = groups.setdefault((task, partition), GroupStats(task, partition))
            g.episodes += 1
            g.actions += n
            seen.add((task, partition))
        for key in seen:
            groups[key].shards += 1
            groups[key].bytes += shard.stat().st_size // len(seen)
    if manifest is not None:
        for rec in manifest.units.values():
            g = groups.setdefault((rec.task, rec.partition), GroupStats(rec.task, rec.partition))
            g.seeds_tried += rec.seeds_tried
            g.failures += len(rec.failures)
            g.reasons.update(f.reason for f in rec.failures)
    return DatasetStats(path, [groups[k] for k in sorted(groups)], manifest)


def human_bytes(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1024 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TB"


def rows(stats: DatasetStats) -> list[list[str]]:
    """Table rows (one per group, then the total) for the CLI and the dataset card."""
    out = []
    for g in [*stats.groups, stats.total()]:
        rate = "-" if g.success_rate is None else f"{100 * g.success_rate:.1f}%"
        per_ep = human_bytes(g.bytes // g.episodes) if g.episodes else "-"
        out.append([g.task, g.partition, str(g.episodes), str(g.actions),
                    f"{g.actions / g.episodes:.2f}" if g.episodes else "-", str(g.seeds_tried or "-"),
                    str(g.failures), rate, str(g.shards), human_bytes(g.bytes), per_ep])
    return out


COLUMNS = ("task", "partition", "episodes", "actions", "act/ep", "tried", "failed", "success", "shards", "size",
           "size/ep")
