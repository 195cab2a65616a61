"""The report of a generated dataset (`vimagen generate --out DIR`): the per-task counts of `vimagen stats`
(generation/stats.py's own table), the list of every episode filterable by task and partition, and a page per
episode with its actions drawn, as `vimagen show` draws them (report/episode.py)."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from vimagen.dataset import parquet_files
from vimagen.generation.manifest import MANIFEST
from vimagen.generation.stats import COLUMNS, DatasetStats, dataset_stats, rows
from vimagen.report.episode import page_name, thumbnail, write_episode
from vimagen.report.evaluation import EpisodeEntry
from vimagen.report.site import DamagedInput, ReportError, Site


@dataclass
class DatasetView:
    path: Path
    stats: DatasetStats
    entries: list[EpisodeEntry]
    shards: list[Path]


def is_dataset(path: Path) -> bool:
    """A `vimagen generate` (or `vimagen merge`) output: it has a manifest."""
    return (path / MANIFEST).is_file()


def read_dataset(path: Path) -> DatasetView:
    """The dataset's counts and episode list (read from its shards' small columns). Raises ReportError for an
    unreadable shard or a dataset with no shard yet."""
    try:
        stats = dataset_stats(path)
        shards = parquet_files(path)
        entries = []
        for shard in shards:
            table = pq.ParquetFile(shard).read(columns=["episode_id", "task", "partition", "seed", "actions"])
            steps = pc.list_value_length(table["actions"]).to_pylist()
            for (eid, task, partition, seed), n in zip(zip(*(table[c].to_pylist() for c in table.column_names[:4])),
                                                       steps):
                entries.append(EpisodeEntry(eid, task, partition, seed, "success", n, "", page_name(eid),
                                            thumbnail(eid)))
    except (ValueError, OSError, pa.ArrowException) as err:
        raise DamagedInput(f"dataset {path}: {str(err).splitlines()[0]}") from None
    if not shards:
        raise ReportError(f"dataset {path} has no shard yet; report it once `vimagen generate` has finished one")
    entries.sort(key=lambda e: (e.task, e.partition, e.seed))
    return DatasetView(path, stats, entries, shards)


def write_dataset(site: Site, data: DatasetView, title: str,
                  on_episode: Callable[[], None] | None = None) -> int:
    """Write the dataset's index and every episode page not yet written; returns the pages written now."""
    pending = {e.episode_id for e in data.entries if not site.exists(e.href)}
    new = 0
    m = data.stats.manifest
    facts = [("source", str(data.path)), ("episodes", str(len(data.entries)))]
    if m is not None:
        facts += [("made by", m.command), ("state", "complete" if m.complete else
                                           f"incomplete: {len(m.units)} of {m.units_planned} shards")]
    for shard in data.shards:
        f = pq.ParquetFile(shard)
        if not pending.intersection(f.read(columns=["episode_id"]).column(0).to_pylist()):
            continue
        for batch in f.iter_batches(batch_size=8):
            for row in batch.to_pylist():
                if row["episode_id"] in pending:
                    write_episode(site, row, [("actions", str(len(row["actions"])))], "../index.html")
                    new += 1
                    if on_episode is not None:
                        on_episode()
    site.page("index.html", "dataset.html", title=title, data=data, columns=COLUMNS, rows=rows(data.stats),
              facts=facts)
    return new
