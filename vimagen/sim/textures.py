"""Procedural textures for VIMA-Bench's 49 texture names and their "dark" variants.

Every texture is a 128 x 128 RGB tile drawn by the small functions below from numpy and cv2 alone; no image
file of VIMA-Bench is used. Randomness comes from a ``numpy.random.Generator`` seeded with the CRC-32 of the
texture's name, so a name always gives the same bytes. The tile is mapped once over a ~0.13 m object rendered
at ~4 mm per pixel (about 32 pixels across), so every feature is drawn at least ~4 texels wide; patterns
repeat seamlessly at the tile border (except the centred swirl and the rainbow).

Names, their order (``TEXTURES`` follows the declaration order of VIMA's ``TexturePedia``) and the dark
variants follow VIMA-Bench: a dark variant is named ``"dark " + name`` (``"dark red"``,
``"dark red and yellow stripe"``, ``"dark blue swirl"``) and exists only for the 33 names VIMA's novel_adj
pool offers in light and dark (``DARKENABLE_TEXTURES``): the plain colours but olive, the stripes, the
two-colour polka dots and the swirls. Darkening lowers the HSV value of every pixel by 0.3 (clipped at 0).
"""

from __future__ import annotations

import os
import tempfile
import zlib
from functools import lru_cache
from itertools import combinations
from pathlib import Path

import cv2
import numpy as np

from vimagen.cache import asset_dir

TEXTURE_VERSION = 1
SIZE = 128  # texels per side of a tile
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
        raise ValueError(
            f"texture {name!r} has no dark variant; those that do: {', '.join(DARKENABLE_TEXTURES)}"
        )
    return DARK_PREFIX + name


def light_name(name: str) -> str:
    """Name of the light variant of a known texture (``"dark red"`` -> ``"red"``, ``"red"`` -> ``"red"``)."""
    _check_known(name)
    return name[len(DARK_PREFIX) :] if name.startswith(DARK_PREFIX) else name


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


def _rgb(name: str) -> np.ndarray:
    return np.array(PLAIN_COLOURS[name], dtype=np.float64)


def _rgb_image(rgb) -> np.ndarray:
    """A flat float image of one RGB colour."""
    return np.broadcast_to(np.asarray(rgb, np.float64), (SIZE, SIZE, 3)).copy()


def _dots(period: float, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Dots at the centre and corners of each lattice cell; seamless when SIZE / period is whole.

    Returns the antialiased dot mask and, per texel, the nearest dot's lattice index (i, j) with corner dots
    offset by the number of cells so both sub-lattices get distinct indices.
    """
    x, y = _grid(4)
    u, v = x / period, y / period
    d_centre = np.hypot(u % 1 - 0.5, v % 1 - 0.5)
    d_corner = np.hypot((u + 0.5) % 1 - 0.5, (v + 0.5) % 1 - 0.5)
    cells = round(SIZE / period)
    corner = d_corner < d_centre
    i = np.where(corner, np.floor(u + 0.5) % cells + cells, np.floor(u) % cells).astype(int)
    j = np.where(corner, np.floor(v + 0.5) % cells, np.floor(v) % cells).astype(int)
    mask = _antialias(np.minimum(d_centre, d_corner) * period < radius)
    return mask, i[::4, ::4], j[::4, ::4]


def _teardrop(centre, length: float, angle: float, bend: float, n: int = 64) -> np.ndarray:
    """Polygon of a paisley teardrop: round head at ``centre``, curled tail pointing along ``angle``."""
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    px = np.cos(t)  # tip at +1, round head at -1
    py = np.sin(t) * np.sin(t / 2.0) ** 2
    py = py + bend * (px + 1.0) ** 2 / 4.0  # curl the tail sideways
    px, py = px * length / 2.0, py * length / 2.0
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([centre[0] + c * px - s * py, centre[1] + s * px + c * py], axis=1)


# ---------------------------------------------------------------------------------------------------------
# Families: each returns a float (SIZE, SIZE, 3) RGB image in 0..255


def _plain(colour: str) -> np.ndarray:
    """Flat colour, exact RGB."""
    return _rgb_image(PLAIN_COLOURS[colour])


def _stripe(c1: str, c2: str) -> np.ndarray:
    """Diagonal bands alternating c1 and c2, six bands across the tile."""
    x, y = _grid(4)
    band = np.floor((x + y) * 6 / SIZE) % 2
    return _mix(_rgb(c1), _rgb(c2), _antialias(band))


def _polka_pair(c1: str, c2: str) -> np.ndarray:
    """Dots of c2 on a c1 ground."""
    mask, _, _ = _dots(SIZE / 3, 10.0)
    return _mix(_rgb(c1), _rgb(c2), mask)


def _swirl(colour: str, rng: np.random.Generator) -> np.ndarray:
    """A two-armed spiral of the colour and near-white, marbled by noise."""
    x, y = _grid()
    dx, dy = x - SIZE / 2, y - SIZE / 2
    r, theta = np.hypot(dx, dy), np.arctan2(dy, dx)
    phase = 2 * theta + 2 * np.pi * r / 26.0 + 2.5 * _noise(rng, 3)
    t = _smoothstep(-0.35, 0.35, np.sin(phase))
    pale = _mix(_rgb(colour), WHITE, 0.85)
    return _mix(_rgb(colour), pale, t)


def _paisley(colour: str, rng: np.random.Generator) -> np.ndarray:
    """Teardrop motifs of the colour (solid drop, pale inner drop, eye dot) on a light ground of its hue."""
    k = 4  # supersampling: draw at 4x, then average down
    canvas = np.zeros((SIZE * k, SIZE * k), np.uint8)  # 0 ground, 110 inner tint, 255 colour
    period = SIZE / 2
    motifs = []
    for row in range(2):
        for col in range(2):
            centre = ((col + 0.25 + 0.5 * (row % 2)) * period, (row + 0.5) * period)
            angle = (col + row) * np.pi + rng.uniform(-0.6, 0.6)  # neighbours point opposite ways
            motifs.append((np.array(centre), angle, rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 0.8)))
    for centre0, angle, bend in motifs:
        back = np.array([np.cos(angle), np.sin(angle)]) * -9.0  # the eye sits in the round head
        for offset in [(ox, oy) for ox in (-SIZE, 0, SIZE) for oy in (-SIZE, 0, SIZE)]:  # wrapped copies tile
            centre = centre0 + offset
            for length, value in ((62.0, 255), (40.0, 110)):
                poly = _teardrop(centre, length, angle, bend)
                cv2.fillPoly(canvas, [np.round(poly * k).astype(np.int32)], value)
            cv2.circle(canvas, tuple(np.round((centre + back) * k).astype(int).tolist()), 5 * k, 255, -1)
    return _mix(_mix(_rgb(colour), WHITE, 0.8), _rgb(colour), _antialias(canvas / 255.0))


def _brick(rng: np.random.Generator) -> np.ndarray:
    """Running-bond red bricks (six courses, three bricks each) with light mortar joints."""
    rows, per_row, joint = 6, 3, 3.0
    h, w = SIZE / rows, SIZE / per_row
    x, y = _grid(4)
    row = np.floor(y / h).astype(int)
    xs = x + (row % 2) * w / 2
    col = (np.floor(xs / w) % per_row).astype(int)
    mortar = _antialias(((y % h) < joint) | ((xs % w) < joint))
    shade = rng.normal(1.0, 0.08, size=(rows, per_row))[row, col][::4, ::4]
    grain = 0.85 + 0.3 * _noise(rng, 20)
    brick = _rgb_image((160, 68, 48)) * (shade * grain)[..., None]
    return _mix(brick, np.array([205.0, 200.0, 190.0]), mortar)


def _tiles(rng: np.random.Generator) -> np.ndarray:
    """A 4 x 4 grid of glazed cream tiles with grey grout."""
    n, grout = 4, 3.0
    x, y = _grid(4)
    s = SIZE / n
    joint = _antialias(((x % s) < grout) | ((y % s) < grout))
    shade = rng.normal(1.0, 0.03, size=(n, n))
    tile_shade = shade[(np.floor(y / s) % n).astype(int), (np.floor(x / s) % n).astype(int)][::4, ::4]
    gloss = 0.95 + 0.08 * _noise(rng, 4)
    tile = _rgb_image((228, 222, 205)) * (tile_shade * gloss)[..., None]
    return _mix(tile, np.array([120.0, 118.0, 112.0]), joint)


def _wooden(rng: np.random.Generator) -> np.ndarray:
    """Light wood: dark growth rings running along x, bent by noise, over fine streaks."""
    _, y = _grid()
    rings = (7 * y / SIZE + 0.9 * _noise(rng, 2)) % 1.0
    late = _smoothstep(0.55, 0.95, rings) * 0.75  # dark late wood closing each ring
    streaks = 0.45 * _noise(rng, 1.5, 40)  # long thin streaks along x
    return _mix(
        np.array([228.0, 192.0, 142.0]), np.array([150.0, 98.0, 52.0]), np.clip(late + streaks - 0.1, 0, 1)
    )


def _granite(rng: np.random.Generator) -> np.ndarray:
    """Grey stone speckled with black, white and pink grains a few texels wide."""
    img = _rgb_image((140, 138, 136)) * (0.85 + 0.3 * _noise(rng, 12))[..., None]
    for rgb, share in (((35, 35, 38), 0.18), ((235, 233, 230), 0.12), ((190, 150, 140), 0.10)):
        grains = _noise(rng, 30)
        img = _mix(
            img, np.array(rgb, np.float64), _smoothstep(0.0, 0.03, grains - np.quantile(grains, 1 - share))
        )
    return img


def _plastic(rng: np.random.Generator) -> np.ndarray:
    """Glossy magenta plastic: a smooth saturated colour with soft, slightly noisy shading."""
    light = 0.9 + 0.2 * _noise(rng, 1.5) + 0.02 * (_noise(rng, 40) - 0.5)
    return _rgb_image((214, 38, 150)) * light[..., None]


def _polka_multi(rng: np.random.Generator) -> np.ndarray:
    """Dots of mixed colours on white."""
    mask, i, j = _dots(SIZE / 3, 10.0)
    palette = np.array(
        [PLAIN_COLOURS[c] for c in ("red", "yellow", "green", "blue", "purple", "orange", "cyan")]
    )
    colour_of_dot = palette[rng.integers(0, len(palette), size=(6, 3))]
    return _mix(WHITE, colour_of_dot[i, j].astype(np.float64), mask)


def _checkerboard() -> np.ndarray:
    """Black and white squares, six across."""
    x, y = _grid(4)
    white = (np.floor(x * 6 / SIZE) + np.floor(y * 6 / SIZE)) % 2
    return _mix(BLACK, WHITE, _antialias(white))


def _tiger(rng: np.random.Generator) -> np.ndarray:
    """Orange fur with five wavy black stripes of varying width."""
    x, _ = _grid()
    fur = _mix(np.array([232.0, 122.0, 28.0]), np.array([250.0, 178.0, 88.0]), _noise(rng, 3))
    s = np.sin(2 * np.pi * (5 * x / SIZE + 0.9 * _noise(rng, 2.5)))
    stripe = _smoothstep(-0.08, 0.08, s - (0.2 + 0.6 * _noise(rng, 4)))
    return _mix(fur, np.array([20.0, 14.0, 10.0]), stripe)


def _magma(rng: np.random.Generator) -> np.ndarray:
    """Dark red-black crust broken into cells by glowing orange-yellow cracks (Voronoi edges on a torus)."""
    x, y = _grid()
    x = x + 10 * (_noise(rng, 3) - 0.5)  # warp so the cracks wander
    y = y + 10 * (_noise(rng, 3) - 0.5)
    seeds = rng.uniform(0, SIZE, size=(14, 2))
    dx = np.abs(x[None] - seeds[:, 0, None, None]) % SIZE
    dy = np.abs(y[None] - seeds[:, 1, None, None]) % SIZE
    d = np.sort(np.hypot(np.minimum(dx, SIZE - dx), np.minimum(dy, SIZE - dy)), axis=0)
    edge = d[1] - d[0]
    crust = _mix(np.array([22.0, 6.0, 6.0]), np.array([120.0, 18.0, 10.0]), _noise(rng, 8))
    glow = np.exp(-edge / 2.5)
    hot = _mix(np.array([255.0, 110.0, 0.0]), np.array([255.0, 225.0, 90.0]), np.exp(-edge / 1.0))
    return _mix(crust, hot, glow)


def _rainbow() -> np.ndarray:
    """Saturated hue bands from red at the top to violet at the bottom."""
    _, y = _grid()
    hue = y / SIZE * 135.0  # cv2 hue runs 0..180; 135 is violet
    hsv = np.stack([hue, np.full_like(y, 230.0), np.full_like(y, 250.0)], axis=-1)
    return cv2.cvtColor(np.round(hsv).astype(np.uint8), cv2.COLOR_HSV2RGB).astype(np.float64)


_PICTURE_DRAWERS = {
    "brick": _brick,
    "tiles": _tiles,
    "wooden": _wooden,
    "granite": _granite,
    "plastic": _plastic,
    "polka dot": _polka_multi,
    "checkerboard": lambda rng: _checkerboard(),
    "tiger": _tiger,
    "magma": _magma,
    "rainbow": lambda rng: _rainbow(),
}


def _draw(name: str) -> np.ndarray:
    """Float RGB image of one of the 49 (light) textures."""
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    if name == NEUTRAL_TEXTURE:
        return _rgb_image(NEUTRAL_RGB)
    if name in PLAIN_COLOURS:
        return _plain(name)
    if name in STRIPES:
        return _stripe(*name.removesuffix(" stripe").split(" and "))
    if name in POLKA_DOT_PAIRS:
        return _polka_pair(*name.removesuffix(" polka dot").split(" and "))
    if name in SWIRLS:
        return _swirl(name.removesuffix(" swirl"), rng)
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


@lru_cache(maxsize=None)
def texture_image(name: str) -> np.ndarray:
    """The texture tile of ``name``: a read-only (128, 128, 3) uint8 RGB array, the same bytes on every call.

    Raises:
        ValueError: ``name`` is not a known texture (the message lists the valid ones).
    """
    _check_known(name)
    if is_dark(name):
        img = _darken(texture_image(light_name(name)))
    else:
        img = _to_uint8(_draw(name))
    img.flags.writeable = False  # shared by the cache
    return img


def cache_dir() -> Path:
    """Folder of the generated textures files (see vimagen.cache.asset_dir)."""
    return asset_dir("textures", TEXTURE_VERSION, __file__)


def texture_path(name: str) -> Path:
    """Path of the PNG of ``name`` in ``cache_dir()``, written on first use (temporary file, then rename).

    Raises:
        ValueError: ``name`` is not a known texture.
    """
    _check_known(name)
    path = cache_dir() / (name.replace(" ", "_") + ".png")
    if path.exists():
        return path
    img = texture_image(name)
    path.parent.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError(f"could not encode texture {name!r} as PNG")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(png.tobytes())
        os.replace(tmp, path)  # atomic: readers see the complete file or none
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def mean_rgb(name: str) -> tuple[int, int, int]:
    """Mean colour of the texture tile, rounded to integers."""
    m = texture_image(name).reshape(-1, 3).mean(axis=0)
    return tuple(int(round(c)) for c in m)


def contact_sheet(names: tuple[str, ...] | list[str] = TEXTURES, columns: int = 8) -> np.ndarray:
    """All ``names`` in one labelled RGB image, each beside a 32-pixel copy (its rendered size)."""
    cell_w, cell_h = SIZE + 40, SIZE + 18
    rows = -(-len(names) // columns)
    sheet = np.full((rows * cell_h, columns * cell_w, 3), 255, np.uint8)
    for k, name in enumerate(names):
        r, c = divmod(k, columns)
        y0, x0 = r * cell_h, c * cell_w
        img = texture_image(name)
        sheet[y0 : y0 + SIZE, x0 : x0 + SIZE] = img
        small = cv2.resize(img, (32, 32), interpolation=cv2.INTER_AREA)
        sheet[y0 : y0 + 32, x0 + SIZE + 4 : x0 + SIZE + 36] = small
        cv2.putText(
            sheet, name, (x0, y0 + SIZE + 13), cv2.FONT_HERSHEY_PLAIN, 0.75, (0, 0, 0), 1, cv2.LINE_AA
        )
    return sheet


if __name__ == "__main__":  # python -m vimagen.sim.textures [out.png]: write a contact sheet to look at
    import sys

    out = sys.argv[1] if len(sys.argv) > 1 else "textures_sheet.png"
    extra = tuple(
        dark_name(n) for n in ("red", "blue and purple stripe", "green and blue polka dot", "purple swirl")
    )
    cv2.imwrite(out, cv2.cvtColor(contact_sheet(TEXTURES + extra), cv2.COLOR_RGB2BGR))
    print(out)
