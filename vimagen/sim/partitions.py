"""VIMA's partitions: training distribution and the evaluation levels L1-L4.

train and L1 share one distribution (L1 uses other seeds); L2 swaps the two texture sets; L3 brings novel shapes and
bases; L4 holds the four novel tasks. A task draws every shape and texture from the `Pools` of its partition.
"""
from __future__ import annotations

from dataclasses import dataclass

from vimagen.sim.textures import TEXTURE_SET_1, TEXTURE_SET_2, TEXTURES

PARTITIONS = ("train", "L1", "L2", "L3", "L4")

TRAIN_TASKS = (
    "visual_manipulation", "scene_understanding", "rotate", "rearrange", "rearrange_then_restore", "novel_adj",
    "novel_noun", "twist", "follow_order", "sweep_without_exceeding", "same_shape", "manipulate_old_neighbor",
    "pick_in_order_then_restore",
)
L4_TASKS = ("sweep_without_touching", "novel_adj_and_noun", "follow_motion", "same_texture")
PARTITION_TASKS: dict[str, tuple[str, ...]] = {
    "train": TRAIN_TASKS,
    "L1": TRAIN_TASKS,
    "L2": TRAIN_TASKS,
    "L3": tuple(t for t in TRAIN_TASKS if t != "sweep_without_exceeding"),
    "L4": L4_TASKS,
}
# First seed of each partition: evaluation seeds start where VIMA's and LLaRA's do, far from training seeds.
# The generator derived from (task, partition, seed) differs per partition anyway, so no two partitions
# ever share an episode.
DEFAULT_SEED = {"train": 0, "L1": 200_000, "L2": 200_000, "L3": 200_000, "L4": 200_000}

SEEN_DRAGGED_SHAPES = (
    "letter A", "letter E", "letter G", "letter M", "letter T", "letter V", "block", "cross", "triangle", "flower",
    "heart", "ring", "pentagon", "L-shaped block",
)
NOVEL_DRAGGED_SHAPES = ("letter R", "diamond", "hexagon", "round", "star")
SEEN_BASES = ("bowl", "frame", "container", "square")
NOVEL_BASES = ("pallet", "pan")
ALL_TEXTURES = TEXTURES
# VIMA's default pools where a level gives no texture sets (L3, L4): the first 24 textures of its declaration
# order for dragged objects, the last 25 for bases.
DEFAULT_DRAGGED_TEXTURES = TEXTURES[: len(TEXTURES) // 2]
DEFAULT_POOL_PARTITIONS = ("L3", "L4")  # levels whose textures are left at each task's VIMA default
DEFAULT_BASE_TEXTURES = TEXTURES[len(TEXTURES) // 2:]


@dataclass(frozen=True)
class Pools:
    """What a task in a partition may draw from."""

    partition: str
    dragged_shapes: tuple[str, ...]
    base_shapes: tuple[str, ...]
    dragged_textures: tuple[str, ...]
    base_textures: tuple[str, ...]


def check_partition(partition: str) -> str:
    if partition not in PARTITIONS:
        raise ValueError(f"unknown partition {partition!r}; choose one of {', '.join(PARTITIONS)}")
    return partition


def pools(partition: str) -> Pools:
    check_partition(partition)
    if partition in ("train", "L1"):
        return Pools(partition, SEEN_DRAGGED_SHAPES, SEEN_BASES, TEXTURE_SET_1, TEXTURE_SET_2)
    if partition == "L2":
        return Pools(partition, SEEN_DRAGGED_SHAPES, SEEN_BASES, TEXTURE_SET_2, TEXTURE_SET_1)
    if partition == "L3":
        return Pools(partition, NOVEL_DRAGGED_SHAPES, NOVEL_BASES, DEFAULT_DRAGGED_TEXTURES, DEFAULT_BASE_TEXTURES)
    # L4: novel tasks over the full pools.
    return Pools(partition, SEEN_DRAGGED_SHAPES + NOVEL_DRAGGED_SHAPES, SEEN_BASES + NOVEL_BASES,
                 DEFAULT_DRAGGED_TEXTURES, DEFAULT_BASE_TEXTURES)
