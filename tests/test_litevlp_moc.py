"""MOC on synthetic image sequences: exactly the static blocks drop, run lengths in kept-token order."""

import pytest

torch = pytest.importorskip("torch")

from litevlp_train import moc

BLOCK = 28


def sequence(n_images: int, grid: int, seed: int, p_change: float = 0.4):
    """Images (1 tile each) where every block of an image changes from the previous one with probability p_change;
    returns the images and the expected static mask (n_images, grid * grid)."""
    g = torch.Generator().manual_seed(seed)
    size = grid * BLOCK
    images = [torch.randn(1, 3, size, size, generator=g)]
    static = [torch.zeros(grid * grid, dtype=torch.bool)]
    for _ in range(n_images - 1):
        image = images[-1].clone()
        changed = torch.rand(grid * grid, generator=g) < p_change
        for t in torch.nonzero(changed).flatten().tolist():
            r, c = divmod(t, grid)
            block = (0, slice(None), slice(r * BLOCK, (r + 1) * BLOCK), slice(c * BLOCK, (c + 1) * BLOCK))
            image[block] += torch.randn(3, BLOCK, BLOCK, generator=g)
        images.append(image)
        static.append(~changed)
    return images, torch.stack(static)


def brute_force_lengths(static: torch.Tensor) -> list[int]:
    """Walk the kept tokens in sequence order (image by image, token by token) and count each run forward."""
    n, tokens = static.shape
    out = []
    for i in range(n):
        for t in range(tokens):
            if static[i, t]:
                continue
            length, j = 1, i + 1
            while j < n and static[j, t]:
                length, j = length + 1, j + 1
            out.append(length)
    return out


def block_major_lengths(static: torch.Tensor) -> list[int]:
    """The same runs listed position by position (what a scan over each block position yields)."""
    n, tokens = static.shape
    out = []
    for t in range(tokens):
        i = 0
        while i < n:
            j = i + 1
            while j < n and static[j, t]:
                j += 1
            out.append(j - i)
            i = j
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_drops_exactly_the_static_blocks(seed):
    images, expected = sequence(6, 4, seed)
    plan = moc.plan(images, ["goal", "goal", "history", "history", "history", "current"], BLOCK, moc.MOCConfig())
    assert torch.equal(plan.keep, ~expected.flatten())
    assert plan.dropped == int(expected.sum()) > 0
    assert plan.keep[: 16].all()  # the first image is never dropped


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_run_lengths_match_brute_force_in_kept_token_order(seed):
    images, static = sequence(7, 3, seed)
    plan = moc.plan(images, ["current"] * 7, BLOCK, moc.MOCConfig())
    assert plan.lengths.tolist() == brute_force_lengths(static)
    assert int(plan.lengths.sum()) == static.numel()  # every image token belongs to exactly one run
    # The order matters: listing the same runs by block position gives another sequence (the public RLT bug).
    assert sorted(block_major_lengths(static)) == sorted(brute_force_lengths(static))
    assert block_major_lengths(static) != brute_force_lengths(static)


def test_eps_threshold_on_normalised_pixels():
    base = torch.zeros(1, 3, 56, 56)
    tiny_change = base.clone()
    tiny_change[0, 0, 0, 0] = 1e-7  # norm 1e-7 < eps: static
    big_change = base.clone()
    big_change[0, 0, 0, 30] = 1e-3  # block (0, 1) changes
    plan = moc.plan([base, tiny_change, big_change], ["current"] * 3, BLOCK, moc.MOCConfig(eps=1e-5))
    assert plan.keep.tolist() == [True] * 4 + [False] * 4 + [False, True, False, False]
    assert plan.lengths.tolist() == [3, 2, 3, 3, 1]
    nothing = moc.plan([base, base, base], ["current"] * 3, BLOCK, moc.MOCConfig(eps=-1.0))
    assert nothing.keep.all() and (nothing.lengths == 1).all()


def test_scope_observations_leaves_goal_images_out():
    image = torch.zeros(1, 3, 56, 56)
    roles = ["goal", "goal", "history", "current"]
    everything = moc.plan([image] * 4, roles, BLOCK, moc.MOCConfig(scope="all"))
    assert everything.keep.tolist() == [True] * 4 + [False] * 12
    assert everything.lengths.tolist() == [4] * 4
    observations = moc.plan([image] * 4, roles, BLOCK, moc.MOCConfig(scope="observations"))
    assert observations.keep.tolist() == [True] * 12 + [False] * 4
    assert observations.lengths.tolist() == [1] * 8 + [2] * 4
    with pytest.raises(ValueError, match="scope"):
        moc.MOCConfig(scope="goals")


def test_images_with_other_tile_counts_are_not_compared():
    one, two = torch.zeros(1, 3, 56, 56), torch.zeros(2, 3, 56, 56)
    plan = moc.plan([one, two, two], ["current"] * 3, BLOCK, moc.MOCConfig())
    assert plan.keep.tolist() == [True] * 4 + [True] * 8 + [False] * 8
    assert plan.lengths.tolist() == [1] * 4 + [2] * 8


def test_length_embedding_row_for_length_one_is_zero():
    emb = moc.LengthEmbedding(4, 8)
    torch.nn.init.normal_(emb.embedding.weight)
    with torch.no_grad():
        emb.embedding.weight[0].zero_()
    out = emb(torch.tensor([1, 2, 4, 9]))
    assert torch.equal(out[0], torch.zeros(8))
    assert torch.equal(out[2], out[3])  # beyond max_run: the last row
