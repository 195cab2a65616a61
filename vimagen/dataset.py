"""Reading generated datasets: shards in order, episodes as plain rows, images decoded on demand."""
from __future__ import annotations

from pathlib import Path
from typing import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from vimagen.recorder import decode_png


def shard_paths(dataset: str | Path) -> list[Path]:
    """The shards of a dataset directory (sorted), or the one shard given."""
    path = Path(dataset)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"dataset {path} does not exist; give a directory made by `vimagen generate`")
    shards = sorted(path.glob("*.parquet"))
    if not shards:
        raise FileNotFoundError(f"no .parquet shards in {path}; give a directory made by `vimagen generate`")
    return shards


def iter_episodes(dataset: str | Path, columns: list[str] | None = None, batch_size: int = 8) -> Iterator[dict]:
    """Every episode as a dict of plain Python values (images as {"bytes", "path"} dicts)."""
    for shard in shard_paths(dataset):
        for batch in pq.ParquetFile(shard).iter_batches(batch_size=batch_size, columns=columns):
            yield from batch.to_pylist()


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
        except pa.ArrowException as err:
            raise ValueError(f"{shard} is not a readable Parquet shard ({err}); regenerate it") from None
        seen += rows
    raise IndexError(f"episode {index} is out of range: the dataset holds {seen} episodes")


def image(cell: dict) -> np.ndarray:
    """Decode an image cell of a row (RGB HxWx3 or segmentation HxW, uint8)."""
    return decode_png(cell["bytes"])
