"""The values several parts of the trainer must agree on, each written once. Nothing heavy is imported here: the
command line checks its options with these before torch is loaded.
"""

from __future__ import annotations

IGNORE_INDEX = -100  # the label of a position that takes no loss (torch's cross_entropy ignore_index)

# Image roles, as the converters write them (converters/samples.py ImageRef.role).
CURRENT_OBSERVATION_ROLES = frozenset({"current", "observation"})  # the frame a sample acts on or describes now
# (d-inbc / litevlp say current, the aux sets observation)
OBSERVATION_ROLES = CURRENT_OBSERVATION_ROLES | {"history"}  # every observation frame; not goal or prompt_asset

BLOCK = 28  # pixels per side of the square one LLM image token covers: 14-pixel patches, 2x2 by pixel shuffle
DEFAULT_EPS = 1e-5  # MOC's static-block threshold (L2 norm of the normalised pixel difference)


def check_tile_size(size: int, option: str = "--image-size") -> int:
    """A tile size the ViT and MOC can use: a positive multiple of `BLOCK`. Raises ValueError."""
    if size < BLOCK or size % BLOCK:
        raise ValueError(f"{option} must be a positive multiple of {BLOCK} (got {size})")
    return size
