"""Multi-observation compression (MOC): LiteVLP's run-length tokenization across the images of one prompt.

The ViT runs on every image. Images are taken in the order the prompt shows them; each is compared with the image
before it, block by block, where a block is the square of pixels one LLM image token covers after pixel shuffle
(28x28 at InternVL's 14-pixel patches and 0.5 downsampling). A block whose normalised pixels differ from the same
block of the previous image by less than `eps` (L2 norm) is static: its token is dropped after the projector. The
first token of each run stays and gets a learnable length embedding (how many images the run lasts), added in the
LLM's embedding space. Run lengths are counted per kept token, in the order the kept tokens take in the sequence
(image-major, then token order within the image), not in the block-major order a per-position scan produces.

A run of length 1 (a token that changes at the next image) adds nothing: the embedding's row for length 1 is
zero and stays zero, so with nothing dropped (eps < 0) the MOC forward is the plain forward.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn

from .constants import DEFAULT_EPS, OBSERVATION_ROLES

SCOPES = ("all", "observations")  # "observations": only the OBSERVATION_ROLES images are compared
DEFAULT_MAX_RUN = 16


@dataclass(frozen=True)
class MOCConfig:
    """How MOC compresses.

    Args:
        enabled: False for the plain forward (every image token kept).
        eps: a block is static when the L2 norm of its pixel difference is below eps (eps < 0: nothing static).
        scope: "all" (goal images take part) or "observations" (only history/current images are compared).
    """

    enabled: bool = True
    eps: float = DEFAULT_EPS
    scope: str = "all"

    def __post_init__(self):
        if self.scope not in SCOPES:
            raise ValueError(f"unknown MOC scope {self.scope!r}; choose one of {', '.join(SCOPES)}")


@dataclass(frozen=True)
class MOCPlan:
    """Which image tokens of one sample stay, and the run length of each kept token.

    Args:
        keep: bool (n_image_tokens,), the sample's image tokens in sequence order.
        lengths: int64 (n_kept,), the number of images each kept token's run lasts, in kept-token order.
    """

    keep: torch.Tensor
    lengths: torch.Tensor

    @property
    def dropped(self) -> int:
        return int((~self.keep).sum())


def block_norms(a: torch.Tensor, b: torch.Tensor, block: int) -> torch.Tensor:
    """L2 norm of a - b over each block x block square: (tiles, 3, S, S) pairs -> (tiles * (S/block)^2,), blocks in
    row-major order within each tile, which is the token order of InternVL's pixel shuffle."""
    tiles, channels, size, _ = a.shape
    if size % block:
        raise ValueError(f"tile size {size} is not a multiple of the MOC block {block}")
    g = size // block
    diff = (a.float() - b.float()).reshape(tiles, channels, g, block, g, block)
    return diff.pow(2).sum(dim=(1, 3, 5)).sqrt().reshape(-1)


def static_tokens(
    images: Sequence[torch.Tensor], roles: Sequence[str], block: int, config: MOCConfig
) -> list[torch.Tensor]:
    """For each image (tiles, 3, S, S), a bool per token: True where the block equals the previous compared image's.

    The first compared image is never static. Images outside the scope are not compared and are skipped by the
    chain (the next image in scope is compared with the last one in scope); an image whose tile count differs
    from the previous one's is compared with nothing (all kept) but is the one the next image is compared with."""
    out: list[torch.Tensor] = []
    previous: torch.Tensor | None = None
    for image, role in zip(images, roles, strict=True):
        tokens = image.shape[0] * (image.shape[-1] // block) ** 2
        in_scope = config.scope == "all" or role in OBSERVATION_ROLES
        static = torch.zeros(tokens, dtype=torch.bool)
        if in_scope:
            if previous is not None and previous.shape == image.shape and config.eps >= 0:
                static = block_norms(image, previous, block) < config.eps
            previous = image
        out.append(static)
    return out


def run_lengths(static: list[torch.Tensor], roles: Sequence[str], config: MOCConfig) -> list[torch.Tensor]:
    """For each image and token, how many images the run starting there lasts (0 where the token is static).

    A run continues into the next compared image while that image's token is static."""
    lengths = [torch.where(s, 0, 1).long() for s in static]  # images outside the scope: runs of 1
    compared = [i for i, r in enumerate(roles) if config.scope == "all" or r in OBSERVATION_ROLES]
    # Walk the compared images backwards, carrying per token the length of the run that continues into the next
    # compared image (non-zero only where that image's token is static, i.e. dropped into this one's run).
    carry: torch.Tensor | None = None
    for i in reversed(compared):
        n = lengths[i].numel()
        total = torch.ones(n, dtype=torch.long)
        if carry is not None and carry.numel() == n:
            total = total + carry
        lengths[i] = torch.where(static[i], 0, total)
        # A static token passes its run on to the previous image; a kept one ends the chain there.
        carry = torch.where(static[i], total, torch.zeros_like(total))
    return lengths


def plan(images: Sequence[torch.Tensor], roles: Sequence[str], block: int, config: MOCConfig) -> MOCPlan:
    """The MOC plan of one sample: its images (each (tiles, 3, S, S), in prompt order) and their roles."""
    if not config.enabled:
        n = sum(im.shape[0] * (im.shape[-1] // block) ** 2 for im in images)
        return MOCPlan(torch.ones(n, dtype=torch.bool), torch.ones(n, dtype=torch.long))
    static = static_tokens(images, roles, block, config)
    lengths = run_lengths(static, roles, config)
    keep = ~torch.cat(static) if static else torch.zeros(0, dtype=torch.bool)
    flat = torch.cat(lengths) if lengths else torch.zeros(0, dtype=torch.long)
    return MOCPlan(keep, flat[keep])


class RunLengthTable(nn.Embedding):
    """The length embedding's table: an `nn.Embedding` that every init path leaves at zero. Its own class because
    transformers 5 initialises leaf modules one by one (a model class outside transformers counts as custom code,
    whose parent modules without own parameters are skipped), so only a check on the leaf itself sees it."""


class LengthEmbedding(nn.Module):
    """The learnable run-length embedding, in the LLM's hidden size. Row 0 (length 1) is fixed at zero; lengths
    above `max_run` share the last row. Zero-initialised (the model's `_init_weights` zeroes the table after
    transformers' default init), so a pretrained model starts out unchanged."""

    def __init__(self, max_run: int, hidden_size: int):
        super().__init__()
        self.max_run = max_run
        self.embedding = RunLengthTable(max_run, hidden_size, padding_idx=0)
        nn.init.zeros_(self.embedding.weight)

    def forward(self, lengths: torch.Tensor) -> torch.Tensor:
        return self.embedding(lengths.clamp(1, self.max_run) - 1)


def compress(
    features: torch.Tensor, keep: torch.Tensor, lengths: torch.Tensor, length_embedding: LengthEmbedding
) -> torch.Tensor:
    """Projected image features (n_image_tokens, hidden) -> the kept ones with their length embedding added."""
    kept = features[keep.to(features.device)]
    return kept + length_embedding(lengths.to(features.device)).to(kept.dtype)
