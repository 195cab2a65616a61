"""LLaRA's geometry: table metres <-> front-view image coordinates, and boxes as text.

Image coordinates are pixels divided by the image size (256 wide, 128 high), origin top-left. The pixel of a
table point is truncated to an integer first (LLaRA's `int(...)`), so a point read back lies within about one
pixel (4-6 mm) of where it was.
"""

from __future__ import annotations

import re

from vimagen.sim.cameras import HEIGHT, WIDTH  # noqa: F401  (the front view's size, re-exported)
from vimagen.sim.world import X_BOUNDS, Y_BOUNDS  # the table's workspace, metres: x rows, y columns

PIXEL_EPSILON = 1e-6  # pixels; far below float32's resolution of a recorded position (about 1e-5 pixels)


def position_to_subpixel(x: float, y: float) -> tuple[float, float]:
    """(column, row) of the table point (x, y) in the front view, not truncated."""
    return (y - Y_BOUNDS[0]) * 251 + 3, (x - X_BOUNDS[0]) * 178 + 34


def position_to_pixel(x: float, y: float) -> tuple[int, int]:
    """(column, row) of the table point (x, y) in the front view, truncated as LLaRA does."""
    col, row = position_to_subpixel(x, y)
    # The epsilon makes the round trip pixel -> metres -> pixel exact (float error would truncate 0.999... to the
    # pixel before), so an executed answer's history text repeats the answer's own numbers.
    return int(col + PIXEL_EPSILON), int(row + PIXEL_EPSILON)


def position_to_image(x: float, y: float) -> tuple[float, float]:
    """Normalised front-view image coordinates of the table point (x, y)."""
    col, row = position_to_pixel(x, y)
    return col / WIDTH, row / HEIGHT


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else min(v, hi)


def image_to_position(u: float, v: float) -> tuple[float, float]:
    """Table (x, y) in metres of normalised image coordinates (u across, v down), clipped to the workspace."""
    px, py = u * WIDTH, v * HEIGHT
    y = _clip((px - 3) / 251 + Y_BOUNDS[0], *Y_BOUNDS)
    x = _clip((py - 34) / 178 + X_BOUNDS[0], *X_BOUNDS)
    return x, y


def box_numbers(
    box: tuple[int, int, int, int], width: int = WIDTH, height: int = HEIGHT
) -> tuple[float, ...]:
    """LLaRA's numbers of a pixel box (x1, y1, x2, y2): floored centre and size without +1, normalised."""
    x1, y1, x2, y2 = box
    return (x1 + x2) // 2 / width, (y1 + y2) // 2 / height, (x2 - x1) / width, (y2 - y1) / height


BOX = re.compile(r"<b>\((.+?), (.+?)\), \{(.+?), (.+?)\}</b>")  # box_text's boxes: their four numbers


def box_text(numbers: tuple[float, ...]) -> str:
    """ "<b>(cx, cy), {w, h}</b>" with three decimals (read back with BOX)."""
    cx, cy, w, h = numbers
    return f"<b>({cx:.3f}, {cy:.3f}), {{{w:.3f}, {h:.3f}}}</b>"
