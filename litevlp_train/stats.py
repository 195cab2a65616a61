"""Image tokens that MOC keeps and drops on a converted set, per task (what `litevlp-train moc-stats` prints).

Reads the shards' rows in batches (images decoded one sample at a time) and applies the same preprocessing and
MOC plan as training, without a model. With a checkpoint (`moc-stats --model CK`) its own image processor, tile
size and block are used, so the figures are those its training sees (the torchvision and PIL processors may resize a
little differently, which can move blocks across eps); without one, the PIL processor at InternVL's 448-pixel tiles
and 28-pixel blocks.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow.parquet as pq

from . import moc
from .constants import BLOCK
from .data import conversation_shards, decode_images, prompt_order, row_turns, tile_images


@dataclass
class TokenCounts:
    samples: int = 0
    image_tokens: int = 0
    kept: int = 0

    @property
    def reduction(self) -> float:
        return 1 - self.kept / self.image_tokens if self.image_tokens else 0.0


@dataclass
class MOCStats:
    tasks: dict[str, TokenCounts] = field(default_factory=lambda: defaultdict(TokenCounts))
    total: TokenCounts = field(default_factory=TokenCounts)


def moc_stats(
    directories: Sequence[str | Path],
    config: moc.MOCConfig,
    image_size: int = 448,
    block: int = BLOCK,
    max_tiles: int = 1,
    image_processor=None,
    limit: int | None = None,
) -> MOCStats:
    from .processor import image_processor as default_processor

    processor = image_processor if image_processor is not None else default_processor(image_size)
    stats = MOCStats()
    for directory in directories:
        for shard in conversation_shards(directory):
            columns = ["task", "images", "image_roles", "conversations"]
            for batch in pq.ParquetFile(shard).iter_batches(columns=columns, batch_size=16):
                for row in batch.to_pylist():
                    if limit is not None and stats.total.samples >= limit:
                        return stats
                    human, _ = row_turns(row)
                    order = prompt_order(human, len(row["images"]))
                    images = decode_images([row["images"][k] for k in order])
                    roles = [row["image_roles"][k] for k in order]
                    p = moc.plan(tile_images(processor, images, max_tiles), roles, block, config)
                    for counts in (stats.tasks[row["task"]], stats.total):
                        counts.samples += 1
                        counts.image_tokens += p.keep.numel()
                        counts.kept += int(p.keep.sum())
    return stats


def checkpoint_geometry(path: str | Path) -> tuple[object, int, int]:
    """(image processor, tile size, block) of a checkpoint, as its training reads its images."""
    import json

    from .data import load_image_processor
    from .model import check_native

    check_native(path)
    config = json.loads((Path(path) / "config.json").read_text())
    vision = config["vision_config"]
    size, patch = vision["image_size"], vision["patch_size"]
    size = size[0] if isinstance(size, (list, tuple)) else size
    patch = patch[0] if isinstance(patch, (list, tuple)) else patch
    return load_image_processor(path), int(size), int(round(patch / config.get("downsample_ratio", 0.5)))


def stats_table(stats: MOCStats, title: str = "MOC image tokens"):
    from rich.table import Table

    table = Table(title=title)
    for name in ("task", "samples", "image tokens", "kept", "dropped", "reduction"):
        table.add_column(name, justify="left" if name == "task" else "right", no_wrap=name == "task")
    rows = sorted(stats.tasks.items()) + [("all", stats.total)]
    for task, c in rows:
        table.add_row(task, str(c.samples), str(c.image_tokens), str(c.kept), str(c.image_tokens - c.kept),
                      f"{c.reduction:.1%}")
    return table
