"""Procedural textures for VIMA-Bench's 49 texture names and their "dark" variants.

Every texture is a 128 x 128 RGB tile drawn by the small functions below from numpy and cv2 alone; no image
file of VIMA-Bench is used. Randomness comes from a ``numpy.random.Generator`` seeded with the CRC-32 of the
texture's name, so a name always gives the same bytes. A tile is mapped once over an object's top (shapes.py
normalises the cap's texture coordinates to its bounding box), so it is drawn as VIMA-Bench's objects show their
texture in the top view, not as its image files look whole: VIMA's meshes give their top face a third to a half
of the image, so its 20-stripe image shows about five wide bands on an object, its 8 x 8 checkerboard about three
squares, its polka dots a dozen. Kinds, scales and colours were learnt from VIMA's images and its top views; the
mean colours are checked against VIMA's measured top views by ``benchmarks/fidelity_textures.py``. Most patterns
repeat seamlessly at the tile border (wall texture coordinates wrap round the perimeter); the swirl, the rainbow
and the stripes' edge bands do not need to.

Names, their order (``TEXTURES`` follows the declaration order of VIMA's ``TexturePedia``) and the dark
variants follow VIMA-Bench: a dark variant is named ``"dark " + name`` (``"dark red"``,
``"dark red and yellow stripe"``, ``"dark blue swirl"``) and exists only for the 33 names VIMA's novel_adj
pool offers in light and dark (``DARKENABLE_TEXTURES``): the plain colours but olive, the stripes, the
two-colour polka dots and the swirls. Darkening lowers the HSV value of every pixel by 0.3 (clipped at 0), as
VIMA's dark colours and its dark stripe and polka-dot images; a dark swirl darkens only its coloured bands and
keeps its white, as VIMA's dark swirl images do.
"""

from __future__ import annotations

import struct
import zlib
from functools import cache
from itertools import combinations
from pathlib import Path

import cv2
import numpy as np

from vimagen.cache import asset_dir
from vimagen.writers import write_bytes_atomic

TEXTURE_VERSION = 5  # 4: one-colour textures are stored as a small tile; 5: as TGA files (see texture_path)
SIZE = 256  # texels per side of a tile
UNIFORM_TILE = 4  # texels per side of the stored file of a one-colour texture
DARK_PREFIX = "dark "
DARK_VALUE_DROP = 0.3  # HSV value lowered by this much (V in [0, 1]), as VIMA's convert_to_darker_color

PLAIN_COLOURS: dict[str, tuple[int, int, int]] = {
    "red": (255, 87, 89),
    "green": (89, 169, 79),
    "blue": (78, 121, 167),
    "yellow": (237, 201, 72),
    "purple": (176, 122, 161),
    "orange": (242, 142, 43),
    "pink": (255, 157, 167),
    "cyan": (118, 183, 178),
    "olive": (128, 128, 0),
}
PATTERN_COLOURS = ("red", "yellow", "green", "blue", "purple")  # VIMA's order for the pattern families
PICTURES = (
    "brick",
    "tiles",
    "wooden",
    "granite",
    "plastic",
    "polka dot",
    "checkerboard",
    "tiger",
    "magma",
    "rainbow",
)
STRIPES = tuple(f"{a} and {b} stripe" for a, b in combinations(PATTERN_COLOURS, 2))
POLKA_DOT_PAIRS = tuple(f"{a} and {b} polka dot" for a, b in combinations(PATTERN_COLOURS, 2))
SWIRLS = tuple(f"{c} swirl" for c in PATTERN_COLOURS)
PAISLEYS = tuple(f"{c} paisley" for c in PATTERN_COLOURS)
_VIMA_PLAIN_ORDER = ("blue", "red", "green", "orange", "yellow", "purple", "pink", "cyan", "olive")

TEXTURES: tuple[str, ...] = PICTURES + STRIPES + POLKA_DOT_PAIRS + SWIRLS + PAISLEYS + _VIMA_PLAIN_ORDER
"""All 49 names in the order of VIMA's TexturePedia.all_entries() (some VIMA tasks slice that list)."""

DARKENABLE_TEXTURES: tuple[str, ...] = _VIMA_PLAIN_ORDER[:-1] + STRIPES + POLKA_DOT_PAIRS + SWIRLS
"""The names that have a dark variant (VIMA's TexturePedia.all_light_dark_entries, light ones)."""

TEXTURE_SET_1: tuple[str, ...] = (
    "red", "green", "yellow", "granite", "polka dot", "tiger", "rainbow",
    "red and yellow stripe", "yellow and green stripe",
    "red and yellow polka dot", "red and green polka dot", "red and blue polka dot",
    "yellow and blue polka dot", "green and blue polka dot",
    "red swirl", "green swirl", "red paisley", "yellow paisley", "green paisley",
)  # fmt: skip
TEXTURE_SET_2: tuple[str, ...] = (
    "blue", "purple", "cyan", "olive", "tiles", "wooden", "plastic", "checkerboard",
    "red and blue stripe", "yellow and blue stripe", "red and purple stripe", "yellow and purple stripe",
    "green and purple stripe", "blue and purple stripe",
    "yellow and purple polka dot", "green and purple polka dot", "blue and purple polka dot",
    "purple swirl", "blue swirl", "blue paisley",
)  # fmt: skip

WHITE = np.array([255.0, 255.0, 255.0])
BLACK = np.array([0.0, 0.0, 0.0])


# ---------------------------------------------------------------------------------------------------------
# Names


def dark_name(name: str) -> str:
    """Name of the dark variant of ``name`` (``"red"`` -> ``"dark red"``); a dark name is returned unchanged.

    Raises:
        ValueError: ``name`` is unknown or has no dark variant in VIMA-Bench (olive, paisleys, pictures).
    """
    if name.startswith(DARK_PREFIX) and name[len(DARK_PREFIX) :] in DARKENABLE_TEXTURES:
        return name
    if name not in DARKENABLE_TEXTURES:
        _check_known(name)
        raise ValueError(f"texture {name!r} has no dark variant; those that do: {', '.join(DARKENABLE_TEXTURES)}")
    return DARK_PREFIX + name


def light_name(name: str) -> str:
    """Name of the light variant of a known texture (``"dark red"`` -> ``"red"``, ``"red"`` -> ``"red"``)."""
    _check_known(name)
    return name.removeprefix(DARK_PREFIX)


def is_dark(name: str) -> bool:
    """Whether ``name`` is the dark variant of a texture."""
    return name.startswith(DARK_PREFIX) and name[len(DARK_PREFIX) :] in DARKENABLE_TEXTURES


# VIMA's neutral grey: the colour of prompt images that must not give an object's texture away (novel_adj,
# novel_noun). Not one of the 49 and never drawn for a scene object.
NEUTRAL_TEXTURE = "gray"
NEUTRAL_RGB = (186, 176, 172)


def is_known(name: str) -> bool:
    """Whether ``name`` is one of the 49 textures, the dark variant of one that has it, or the neutral grey."""
    return name in TEXTURES or is_dark(name) or name == NEUTRAL_TEXTURE


def _check_known(name: str) -> None:
    if not is_known(name):
        raise ValueError(
            f"unknown texture {name!r}; valid names: {', '.join(TEXTURES)}; "
            f"and 'dark <name>' for: {', '.join(DARKENABLE_TEXTURES)}"
        )


# ---------------------------------------------------------------------------------------------------------
# Drawing helpers (float images in 0..255, masks in 0..1)


def _grid(supersample: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Texel-centre coordinates (x, y) in 0..SIZE, ``supersample`` samples per texel per axis."""
    c = (np.arange(SIZE * supersample) + 0.5) / supersample
    return np.meshgrid(c, c)


def _antialias(mask: np.ndarray) -> np.ndarray:
    """Average a supersampled 0/1 mask down to SIZE x SIZE coverage."""
    return cv2.resize(mask.astype(np.float32), (SIZE, SIZE), interpolation=cv2.INTER_AREA)


def _noise(rng: np.random.Generator, cycles: float, cycles_y: float | None = None) -> np.ndarray:
    """Smooth seamless noise in 0..1: a random spectrum low-passed at ``cycles`` per tile (Gaussian)."""
    f = np.fft.fftfreq(SIZE, 1.0 / SIZE)
    fx, fy = np.meshgrid(f, f)
    gain = np.exp(-((fx / cycles) ** 2) - (fy / (cycles_y or cycles)) ** 2)
    gain[0, 0] = 0.0
    spectrum = (rng.normal(size=(SIZE, SIZE)) + 1j * rng.normal(size=(SIZE, SIZE))) * gain
    n = np.real(np.fft.ifft2(spectrum))
    return (n - n.min()) / (n.max() - n.min())


def _mix(a, b, t: np.ndarray | float) -> np.ndarray:
    """Blend colours/images ``a`` -> ``b`` by ``t`` (a 2-D mask or a scalar)."""
    t = np.asarray(t, dtype=np.float64)
    if t.ndim == 2:
        t = t[..., None]
    return np.asarray(a, np.float64) * (1.0 - t) + np.asarray(b, np.float64) * t


def _smoothstep(lo: float, hi: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _share(x: np.ndarray, share: float, soft: float = 0.02) -> np.ndarray:
    """Soft mask of the ``share`` of texels where ``x`` is largest (a quantile threshold, so the area is exact)."""
    return _smoothstep(0.0, soft, x - np.quantile(x, 1.0 - share))


def _rgb(name: str) -> np.ndarray:
    return np.array(PLAIN_COLOURS[name], dtype=np.float64)


def _rgb_image(rgb) -> np.ndarray:
    """A flat float image of one RGB colour."""
    return np.broadcast_to(np.asarray(rgb, np.float64), (SIZE, SIZE, 3)).copy()


def _uv(supersample: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Sample coordinates as fractions of the image: u to the right, v down (row order, as the image is stored)."""
    x, y = _grid(supersample)
    return x / SIZE, y / SIZE


def _staggered_lattice(
    du: float, dv: float, u0: float, v0: float, aspect: float = 1.0, supersample: int = 4
) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the distance (in u units, v scaled by ``aspect``) to the nearest point of a lattice of rows
    ``dv`` apart from v0, points ``du`` apart from u0, odd rows shifted by half of du; and that point's index."""
    u, v = _uv(supersample)
    best_d = np.full(u.shape, np.inf)
    best_i = np.zeros(u.shape, int)
    base_row = np.floor((v - v0) / dv + 0.5)
    for shift in (-1, 0, 1):  # the nearest point lies in this sample's row or a neighbouring one
        row = base_row + shift
        offset = u0 + 0.5 * du * (row % 2)
        col = np.round((u - offset) / du)
        d = np.hypot(u - (offset + col * du), (v - (v0 + row * dv)) * aspect)
        closer = d < best_d
        best_d = np.where(closer, d, best_d)
        best_i = np.where(closer, (row + 1000) * 1000 + col + 1000, best_i).astype(int)
    return best_d, best_i


def _teardrop(centre, length: float, angle: float, bend: float, n: int = 48) -> np.ndarray:
    """Polygon of a paisley teardrop: round head at ``centre``, curled tail pointing along ``angle``."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    px = np.cos(t)  # tip at +1, round head at -1
    py = np.sin(t) * np.sin(t / 2.0) ** 2
    py = py + bend * (px + 1.0) ** 2 / 4.0  # curl the tail sideways
    px, py = px * length / 2.0, py * length / 2.0
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([centre[0] + c * px - s * py, centre[1] + s * px + c * py], axis=1)


# ---------------------------------------------------------------------------------------------------------
# Families: each returns a float (SIZE, SIZE, 3) RGB image in 0..255.
#
# A tile is laid out as VIMA-Bench's image of that texture is: shapes.py maps it onto each shape as VIMA's mesh maps
# VIMA's image (a kit shape's top shows about a third of it, a block's top one corner quarter), so the pattern's
# kind, scale, orientation and layout are those of VIMA's image (20 vertical stripes, 6 x 6 checker squares, a
# staggered lattice of polka dots, a twelve-armed pinwheel about the centre, a rainbow from magenta at the top to
# red at the bottom), and each shape shows the part of the pattern it shows in VIMA. Colours are VIMA's colour
# values, and shares and shades were set so the top views match VIMA's measured ones (vimabench-measured.json).


def _plain(colour: str) -> np.ndarray:
    """Flat colour, exact RGB."""
    return _rgb_image(PLAIN_COLOURS[colour])


STRIPE_BANDS = 20  # vertical bands across the image, c1 first at the left edge, as VIMA's
STRIPE_FIRST_SHARE = 0.5  # of each pair of bands


def _stripe(c1: str, c2: str) -> np.ndarray:
    """Straight vertical bands of equal width alternating c1 and c2, c1 at the left edge."""
    u, _ = _uv()
    phase = (u * STRIPE_BANDS / 2) % 1.0
    return _mix(_rgb(c2), _rgb(c1), _antialias(phase < STRIPE_FIRST_SHARE))


# Staggered rows of round dots: (du, dv, u0, v0, radius in u units); the image is a little wider than tall in
# VIMA (1920 x 1600), so in texture coordinates a dot is 1.2 times as tall as wide and rows are close together.
POLKA_DOT_LATTICE = (0.152, 0.09, 0.042, 0.05, 0.0268)
POLKA_DOT_ASPECT = 1.2


def _polka_dots(radius: float | None = None) -> np.ndarray:
    du, dv, u0, v0, r = POLKA_DOT_LATTICE
    d, _ = _staggered_lattice(du, dv, u0, v0, aspect=1.0 / POLKA_DOT_ASPECT)
    return _antialias(d < (radius or r))


def _polka_pair(c1: str, c2: str) -> np.ndarray:
    """Dots of c1 on a c2 ground: VIMA's "red and yellow polka dot" is red dots on yellow (a fifth of the area)."""
    return _mix(_rgb(c2), _rgb(c1), _polka_dots())


def _polka_multi(rng: np.random.Generator) -> np.ndarray:
    """VIMA's plain "polka dot": near-black dots on white, on the same lattice."""
    return _mix(WHITE, np.array([10.0, 10.0, 10.0]), _polka_dots(0.0257))


SWIRL_ARMS = 12  # pinwheel arms of the colour about the image centre, as many of white between them
SWIRL_COLOUR_SHARE = 0.52
SWIRL_CURL = 4.4  # radians the arms turn per image width, once clear of the hub


def _swirl(colour: str, rng: np.random.Generator, dark: bool = False) -> np.ndarray:
    """A pinwheel about the image centre: twelve arms of the colour and white, curling as they widen. A dark swirl
    darkens only the coloured arms (VIMA's dark swirls keep their white)."""
    u, v = _uv()
    du, dv = u - 0.5, v - 0.5
    r, theta = np.hypot(du, dv), np.arctan2(dv, du)
    curl = SWIRL_CURL * r * r / (r + 0.1)  # turns slowly near the hub, then steadily
    arm = _antialias((SWIRL_ARMS * (theta + curl) / (2 * np.pi)) % 1.0 < SWIRL_COLOUR_SHARE)
    rgb = _rgb(colour)
    if dark:
        rgb = _darken(rgb[None, None]).astype(np.float64)[0, 0]
    return _mix(WHITE, rgb, arm)


PAISLEY_PRINT = np.array([250.0, 248.0, 246.0])  # the print's white, on cloth
PAISLEY_CELLS = (14, 12)  # motifs across and down: a fine print
PAISLEY_CELLS_BY_COLOUR = {"blue": (20, 17)}  # VIMA's blue paisley is printed finer than the others


def _paisley_ground(colour: str) -> np.ndarray:
    """The dyed ground of a paisley: the colour a little greyed, as VIMA's paisley prints are."""
    return 0.85 * _rgb(colour) + 0.15 * 168.0


def _paisley(colour: str, rng: np.random.Generator) -> np.ndarray:
    """A fine white print on the dyed ground: teardrops (with a ground-coloured inner drop and an eye), five-petal
    flowers and scattered dots, alternating on a jittered 14 x 12 grid, covering about two fifths of the area."""
    k = 4
    canvas = np.zeros((SIZE * k, SIZE * k), np.uint8)  # 255 print, 0 ground
    cols, rows = PAISLEY_CELLS_BY_COLOUR.get(colour, PAISLEY_CELLS)
    su, sv = SIZE / cols, SIZE / rows
    step = min(su, sv)

    def disc(c, r):
        cv2.circle(canvas, tuple(np.round(c * k).astype(int).tolist()), round(r * k), 255, -1)

    for row in range(rows):
        for col in range(cols):
            centre = np.array([(col + 0.5) * su, (row + 0.5) * sv]) + rng.uniform(-0.2, 0.2, 2) * step
            angle, kind = rng.uniform(0, 2 * np.pi), (row + col) % 2  # alternate: an even print
            length, bend = rng.uniform(1.0, 1.3) * step, rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 0.8)
            if kind == 0:  # teardrop
                cv2.fillPoly(canvas, [np.round(_teardrop(centre, length, angle, bend) * k).astype(np.int32)], 255)
                inner = _teardrop(centre, 0.55 * length, angle, bend)
                cv2.fillPoly(canvas, [np.round(inner * k).astype(np.int32)], 0)
                disc(centre - 0.22 * length * np.array([np.cos(angle), np.sin(angle)]), 0.09 * step)
            else:  # flower: five petals round a centre
                for a in angle + np.arange(5) * 2 * np.pi / 5:
                    disc(centre + 0.21 * step * np.array([np.cos(a), np.sin(a)]), 0.16 * step)
            for a in rng.uniform(0, 2 * np.pi, 2):  # filler dots between motifs
                disc(centre + 0.58 * step * np.array([np.cos(a), np.sin(a)]), 0.07 * step)
    return _mix(_paisley_ground(colour), PAISLEY_PRINT, _antialias(canvas / 255.0))


def _brick(rng: np.random.Generator) -> np.ndarray:
    """Running-bond salmon-red bricks, 17 courses of six and a half, with thin light mortar joints."""
    courses, per_course, joint = 17, 6.5, 0.011
    u, v = _uv()
    h, w = 1.0 / courses, 1.0 / per_course
    course = np.floor(v / h)
    us = u + (course % 2) * w / 2
    brick_id = (course * 100 + np.floor(us / w)).astype(int)
    mortar = _antialias(((v % h) < joint) | ((us % w) < joint * 0.9))
    shade = 1.0 + 0.05 * rng.standard_normal(100 * (courses + 1))[brick_id % (100 * (courses + 1))][::4, ::4]
    grain = 0.92 + 0.16 * _noise(rng, 60)
    brick = _rgb_image((186, 117, 100)) * (shade * grain)[..., None]
    return _mix(brick, np.array([190.0, 168.0, 152.0]), mortar)


def _tiles(rng: np.random.Generator) -> np.ndarray:
    """Penny-round mosaic: round tiles in staggered rows, thirteen across, in three muted colours; dark grout."""
    palette = np.array([(122.0, 137.0, 139.0), (171.0, 145.0, 138.0), (174.0, 186.0, 174.0)])
    du = 1.0 / 13
    _, index = _staggered_lattice(du, du * 0.87, du / 2, du / 2, supersample=1)
    colours = palette[rng.integers(0, len(palette), size=4099)]  # a colour per tile, hashed by its index
    tile = colours[index % 4099] * (0.99 + 0.12 * _noise(rng, 40))[..., None]
    grout = _rgb_image((84.0, 80.0, 72.0)) * (0.85 + 0.3 * _noise(rng, 60))[..., None]
    disc, _ = _staggered_lattice(du, du * 0.87, du / 2, du / 2)
    return _mix(grout, tile, _antialias(disc < 0.43 * du))


def _wooden(rng: np.random.Generator) -> np.ndarray:
    """Light wood flooring: eight vertical boards, each cut into planks of their own shade, with fine grain."""
    boards = 8
    u, v = _uv(1)
    board = np.floor(u * boards).astype(int) % boards
    cuts = rng.uniform(0, 1, size=boards)  # where each board's planks meet
    plank = board * 2 + ((v + cuts[board]) % 1.0 < 0.5)
    shade = 1.0 + 0.04 * rng.standard_normal(2 * boards)[plank]
    grain = _noise(rng, 60, 3)  # streaks: fine across a board, long along it
    wood = _mix(np.array([233.0, 192.0, 146.0]), np.array([205.0, 158.0, 106.0]), _smoothstep(0.3, 0.75, grain))
    joint = _smoothstep(0.004, 0.0, np.abs(((u * boards + 0.5) % 1.0) - 0.5) / boards)  # a faint line between
    return _mix(wood * shade[..., None], np.array([190.0, 145.0, 98.0]), 0.6 * joint)


def _granite(rng: np.random.Generator) -> np.ndarray:
    """Pale green-grey stone, mottled, with grey grains and dark blue-black specks a few texels wide."""
    img = _mix(np.array([204.0, 217.0, 210.0]), np.array([178.0, 191.0, 188.0]), _noise(rng, 10))
    for rgb, share in (((136, 148, 151), 0.12), ((72, 80, 90), 0.06)):
        grains = _noise(rng, 64) + 0.4 * _noise(rng, 8)  # grains gather in clouds
        img = _mix(img, np.array(rgb, np.float64), _share(grains, share))
    return img


def _plastic(rng: np.random.Generator) -> np.ndarray:
    """Crumpled white-grey plastic film: flat facets of slightly different grey, thin bright and dark creases."""
    x, y = _grid()
    seeds = rng.uniform(0, SIZE, size=(40, 2))
    dx = np.abs(x[None] - seeds[:, 0, None, None])
    dy = np.abs(y[None] - seeds[:, 1, None, None])
    d = np.hypot(np.minimum(dx, SIZE - dx), np.minimum(dy, SIZE - dy))
    order = np.argsort(d, axis=0)
    nearest = order[0]
    d_sorted = np.take_along_axis(d, order[:2], axis=0)
    facet = rng.normal(0.0, 5.5, size=len(seeds))[nearest]
    crease = np.exp(-(d_sorted[1] - d_sorted[0]) / 2.0)
    bright = rng.random(len(seeds))[nearest] < 0.5  # a crease is a ridge (bright) or a fold (dark)
    grey = 227.0 + facet + np.where(bright, 24.0, -18.0) * crease
    return np.repeat(grey[..., None], 3, axis=2) - np.array([0.0, 1.0, 1.0])


def _checkerboard(rng: np.random.Generator) -> np.ndarray:
    """Six by six squares of pale grey marble (the top-left one light) and dark slate, veined by noise."""
    u, v = _uv()
    light = _antialias((np.floor(u * 6) + np.floor(v * 6)) % 2 == 0)
    veins = np.abs(_noise(rng, 12) - 0.5)  # marble: thin lines where the noise crosses its middle
    marble = _mix(np.array([194.0, 188.0, 173.0]), np.array([152.0, 147.0, 136.0]), _smoothstep(0.03, 0.0, veins))
    slate = _rgb_image((80.0, 79.0, 75.0)) * (0.9 + 0.2 * _noise(rng, 30))[..., None]
    return _mix(slate, marble, light)


TIGER_STRIPES = 17  # dark stripes across the image, running down it
TIGER_WIDTH = -0.1


def _tiger(rng: np.random.Generator) -> np.ndarray:
    """Orange fur with some seventeen long wavy near-black stripes running down, tapering, brown at their edges."""
    u, v = _uv(1)
    fur = _mix(np.array([228.0, 156.0, 38.0]), np.array([206.0, 134.0, 30.0]), _noise(rng, 6))
    s = np.sin(2 * np.pi * (TIGER_STRIPES * u + 0.15 * v + 1.6 * _noise(rng, 2.5, 4.0)))
    width = TIGER_WIDTH + 0.6 * _noise(rng, 6.0, 8.0)  # where high the stripe thins or breaks off
    d = s - width
    img = _mix(fur, np.array([23.0, 11.0, 4.0]), _smoothstep(0.0, 0.12, d))
    return _mix(img, np.array([126.0, 82.0, 20.0]), 0.6 * np.clip(1.0 - np.abs(d + 0.08) / 0.16, 0.0, 1.0))


def _magma(rng: np.random.Generator) -> np.ndarray:
    """Near-black crust with dark red patches, crossed by thin wandering veins glowing orange."""
    crust = _mix(np.array([14.0, 2.0, 1.0]), np.array([80.0, 14.0, 5.0]), _smoothstep(0.4, 0.85, _noise(rng, 10)))
    ridge = 1.0 - np.abs(2.0 * _noise(rng, 9) - 1.0)  # 1 where the noise crosses its middle: wandering lines
    ridge2 = 1.0 - np.abs(2.0 * _noise(rng, 16) - 1.0)
    glow = _smoothstep(0.89, 0.985, np.maximum(ridge, 0.95 * ridge2))
    hot = _mix(np.array([150.0, 35.0, 8.0]), np.array([235.0, 110.0, 20.0]), _smoothstep(0.9, 1.0, glow))
    return _mix(crust, hot, glow)


# The rainbow down the image, (v, hue in degrees, HSV value): magenta at the top, through a deep blue, bright cyan,
# a deeper green and bright yellow to red at the bottom, at full saturation.
RAINBOW = (
    (0.0, 315.0, 1.0), (0.12, 315.0, 1.0), (0.28, 238.0, 0.62), (0.40, 185.0, 1.0), (0.52, 170.0, 0.74),
    (0.60, 100.0, 0.9), (0.72, 60.0, 1.0), (0.88, 0.0, 1.0), (1.0, 0.0, 1.0),
)  # fmt: skip


def _rainbow(rng: np.random.Generator) -> np.ndarray:
    """A smooth hue gradient down the image, constant along each row."""
    _, v = _uv(1)
    at, hue, value = zip(*RAINBOW, strict=True)
    h = np.interp(v, at, hue) / 2.0  # cv2 hue runs 0..180
    hsv = np.stack([h, np.full_like(v, 255.0), 255.0 * np.interp(v, at, value)], axis=-1)
    return cv2.cvtColor(np.round(hsv).astype(np.uint8), cv2.COLOR_HSV2RGB).astype(np.float64)


_PICTURE_DRAWERS = {
    "brick": _brick,
    "tiles": _tiles,
    "wooden": _wooden,
    "granite": _granite,
    "plastic": _plastic,
    "polka dot": _polka_multi,
    "checkerboard": _checkerboard,
    "tiger": _tiger,
    "magma": _magma,
    "rainbow": _rainbow,
}


def _draw(name: str) -> np.ndarray:
    """Float RGB image of one of the 49 (light) textures, or of a dark swirl."""
    rng = np.random.default_rng(zlib.crc32(light_name(name).encode()))  # a dark swirl keeps its light twin's draws
    if name == NEUTRAL_TEXTURE:
        return _rgb_image(NEUTRAL_RGB)
    if name in PLAIN_COLOURS:
        return _plain(name)
    if name in STRIPES:
        return _stripe(*name.removesuffix(" stripe").split(" and "))
    if name in POLKA_DOT_PAIRS:
        return _polka_pair(*name.removesuffix(" polka dot").split(" and "))
    if light_name(name) in SWIRLS:
        return _swirl(light_name(name).removesuffix(" swirl"), rng, dark=is_dark(name))
    if name in PAISLEYS:
        return _paisley(name.removesuffix(" paisley"), rng)
    return _PICTURE_DRAWERS[name](rng)


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _darken(img: np.ndarray) -> np.ndarray:
    """Lower each pixel's HSV value by DARK_VALUE_DROP; scaling RGB by V'/V keeps hue and saturation."""
    rgb = img.astype(np.float64) / 255.0
    v = rgb.max(axis=-1, keepdims=True)
    scale = np.divide(np.maximum(v - DARK_VALUE_DROP, 0.0), v, out=np.zeros_like(v), where=v > 0)
    return _to_uint8(rgb * scale * 255.0)


# ---------------------------------------------------------------------------------------------------------
# Public access


@cache
def texture_image(name: str) -> np.ndarray:
    """The texture tile of ``name``: a read-only (128, 128, 3) uint8 RGB array, the same bytes on every call.

    Raises:
        ValueError: ``name`` is not a known texture (the message lists the valid ones).
    """
    _check_known(name)
    if is_dark(name) and light_name(name) not in SWIRLS:
        img = _darken(texture_image(light_name(name)))
    else:
        img = _to_uint8(_draw(name))
    img.flags.writeable = False  # shared by the cache
    return img


def cache_dir() -> Path:
    """Folder of the generated textures files (see vimagen.cache.asset_dir)."""
    return asset_dir("textures", TEXTURE_VERSION, __file__)


def texture_path(name: str) -> Path:
    """Path of the texture file of ``name`` in ``cache_dir()``, written on first use (temporary file, then rename).

    The file is an uncompressed TGA: PyBullet decodes every texture again after each resetSimulation, and its
    decoder reads a TGA in about half the time of even a stored (uncompressed) PNG of the same texels.

    Raises:
        ValueError: ``name`` is not a known texture.
    """
    _check_known(name)
    path = cache_dir() / (name.replace(" ", "_") + ".tga")
    if path.exists():
        return path
    img = texture_image(name)
    if (img == img[0, 0]).all():
        # One colour (the plain colours and their dark variants): TinyRenderer samples that colour from a tile of
        # any size, so the frames are the same bytes, and a 4-texel tile loads for nothing.
        img = np.ascontiguousarray(img[:UNIFORM_TILE, :UNIFORM_TILE])
    write_bytes_atomic(path, tga_bytes(img))  # the cache is shared by every worker: complete or absent
    return path


def tga_bytes(rgb: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 RGB image as an uncompressed 24-bit TGA, rows stored from the top (descriptor bit 5)."""
    height, width = rgb.shape[:2]
    header = struct.pack("<BBBHHBHHHHBB", 0, 0, 2, 0, 0, 0, 0, 0, width, height, 24, 0x20)
    return header + np.ascontiguousarray(rgb[:, :, ::-1]).tobytes()  # TGA stores BGR


def mean_rgb(name: str) -> tuple[int, int, int]:
    """Mean colour of the texture tile, rounded to integers."""
    m = texture_image(name).reshape(-1, 3).mean(axis=0)
    return tuple(round(float(c)) for c in m)


def contact_sheet(names: tuple[str, ...] | list[str] = TEXTURES, columns: int = 8, cell: int = 128) -> np.ndarray:
    """All ``names`` in one labelled RGB image, each tile shown ``cell`` pixels wide beside a copy at a third of
    that (about the part of it one object shows, at its rendered size)."""
    cell_w, cell_h = cell + 48, cell + 18
    rows = -(-len(names) // columns)
    sheet = np.full((rows * cell_h, columns * cell_w, 3), 255, np.uint8)
    for k, name in enumerate(names):
        r, c = divmod(k, columns)
        y0, x0 = r * cell_h, c * cell_w
        img = cv2.resize(texture_image(name), (cell, cell), interpolation=cv2.INTER_AREA)
        sheet[y0 : y0 + cell, x0 : x0 + cell] = img
        small = cv2.resize(img, (cell // 3, cell // 3), interpolation=cv2.INTER_AREA)
        sheet[y0 : y0 + cell // 3, x0 + cell + 4 : x0 + cell + 4 + cell // 3] = small
        cv2.putText(sheet, name, (x0, y0 + cell + 13), cv2.FONT_HERSHEY_PLAIN, 0.75, (0, 0, 0), 1, cv2.LINE_AA)
    return sheet


if __name__ == "__main__":  # python -m vimagen.sim.textures [out.png]: write a contact sheet to look at
    import sys

    out = sys.argv[1] if len(sys.argv) > 1 else "textures_sheet.png"
    extra = tuple(dark_name(n) for n in ("red", "blue and purple stripe", "green and blue polka dot", "purple swirl"))
    png = cv2.imencode(".png", cv2.cvtColor(contact_sheet(TEXTURES + extra), cv2.COLOR_RGB2BGR))[1]
    write_bytes_atomic(out, png.tobytes())
    print(out)
