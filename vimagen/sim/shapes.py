"""Procedural geometry for VIMA-Bench's 29 object shapes, written once as OBJ files and cached on disk.

Every mesh is generated here from a few numbers per shape; no mesh of VIMA-Bench is used. A shape gives two
files in ``cache_dir()``: ``<slug>.obj``, the visual mesh (v, vt, vn, triangles; one mesh that takes one
texture), and ``<slug>_collision.obj``, one ``o`` block per convex piece (PyBullet turns each block into one
convex hull of a compound shape, so concave outlines and receptacles keep their holes). One file serves every
size: callers pass ``meshScale = size / spec.size`` to PyBullet.

Frames and conventions (at scale 1):
- z is centred: the mesh spans z in [-h/2, h/2], so an object resting on the table has its origin at z = h/2.
- Dragged objects and boxes have their area centroid (their centre of mass at uniform density) at the origin,
  so symmetric shapes also turn onto themselves about it. Their bounding box has the extents of ``spec.size``
  but is centred on the origin only for centrally symmetric shapes (a triangle's box centre is 14 mm off, an
  L-block's 14 mm in x and in y, a heart's 10 mm, a letter's up to 7 mm).
- Bases and sweep parts are fixed (mass 0): their origin is the centre of what they receive (the pan's dish,
  the centre line square of the three-sided rectangle), not their bounding-box centre.
- Flat outlines are drawn upright in a 2D frame with u = right and v = up, which maps to world y = u and x = -v
  (the top camera shows +y to the right and +x downward), then turned the way VIMA's mesh of that shape lies at
  yaw 0 (its letters lie on their right side; VIMA's prompt assets turn them +90 degrees, upright again).
- Texture coordinates put the image where VIMA's meshes put it (see "texture coordinates" below): kit shapes
  show about a third of the image, turned and placed as on VIMA's mesh; box-like pieces show TinyRenderer's
  box mapping, one corner quarter of the image per face.

Sizes are what VIMA-Bench renders, not the larger size_range of its object encyclopedia, which it only uses to
reserve room when placing objects (kept here as ``VIMA_NOMINAL_SIZE``): a dragged shape of VIMA scale factor k
is about 0.06 k m across (0.108 m for the letters' k = 1.8) and 0.018 k m thick; the frame is 0.18 m, not
0.225 m. Files are deterministic (same bytes on every run) and written atomically (temporary file in the same
folder, then ``os.replace``), so parallel workers never see half a file. PyBullet adds a 1 mm collision margin
around every convex piece, so a body rests about 1 mm above its support.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from vimagen.cache import asset_dir
from vimagen.writers import atomic_path

ASSET_VERSION = 4

NO_SYMMETRY = 2 * math.pi
# Round things look the same at every yaw. A small positive period (1 degree) keeps "yaw modulo symmetry"
# arithmetic defined while making every yaw match within the 15 degree rotation tolerance.
CIRCULAR_SYMMETRY = math.radians(1.0)


@dataclass(frozen=True)
class ShapeSpec:
    """What the rest of vimagen needs to know about a shape."""

    name: str  # VIMA's obj_name: "letter A", "L-shaped block", "shorter block", "three-sided rectangle", ...
    category: str  # "dragged" | "box" | "base" | "sweep"
    size: tuple[float, float, float]  # bounding-box extents x, y, z in metres at scale 1
    symmetry: float  # smallest yaw (radians) that maps the shape onto itself; 2 pi = none
    profile: str | None  # "square-like" | "circle-like" | None (the same_shape task's profiles)
    mass: float  # kg; 0.0 = fixed body (bases, sweep parts)


@dataclass(frozen=True)
class ShapeAsset:
    spec: ShapeSpec
    visual_path: Path  # OBJ with v, vt, vn and triangles: one texture-mapped mesh
    collision_path: Path  # OBJ with one `o` block per convex piece, each a closed convex polyhedron


# ============================================================================ geometry records


@dataclass
class _Solid:
    """A closed convex polyhedron: vertices (n, 3) and faces as index loops, CCW seen from outside."""

    verts: np.ndarray
    faces: list[tuple[int, ...]]


@dataclass
class _Outline:
    """A flat shape to extrude: convex parts (CCW (u, v) polygons) that tile the outline without overlap.

    `visual` tiles the outline exactly; `collision` are the physics pieces (often the same polygons, coarser
    for round shapes). The outline itself (with holes) is found as the part edges that no other part shares.
    """

    visual: list[np.ndarray]
    collision: list[np.ndarray]
    footprint: float  # the longer side of the bounding box, metres
    height: float


@dataclass
class _Geometry:
    """Final geometry in world coordinates (metres, scale 1)."""

    visual_triangles: list[tuple[np.ndarray, np.ndarray, np.ndarray]]  # (3x3 positions, 3x2 uvs, normal)
    pieces: list[_Solid]


# ============================================================================ 2D helpers


def _rect(u0: float, v0: float, u1: float, v1: float) -> np.ndarray:
    return np.array([(u0, v0), (u1, v0), (u1, v1), (u0, v1)], float)


def _poly(*pts) -> np.ndarray:
    return np.array(pts, float)


def _arc(centre, radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    """n + 1 points from angle a0 to a1 (radians) on a circle, both ends included."""
    a = np.linspace(a0, a1, n + 1)
    return np.stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)], axis=1)


def _regular(n: int, radius: float, phase: float) -> np.ndarray:
    """Regular n-gon, CCW, first vertex at angle `phase`."""
    a = phase + 2 * math.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)


def _mirror_u(poly: np.ndarray, axis: float = 0.0) -> np.ndarray:
    """Mirror image across the vertical line u = axis, re-ordered to stay CCW."""
    out = poly.copy()
    out[:, 0] = 2 * axis - out[:, 0]
    return out[::-1].copy()


def _rot90(poly: np.ndarray, k: int) -> np.ndarray:
    """Rotate by k quarter turns about the origin exactly (no trigonometry: shared edges stay bit-equal)."""
    out = poly.copy()
    for _ in range(k % 4):
        out = np.stack([-out[:, 1], out[:, 0]], axis=1)
    return out


def _area_centroid(polys: list[np.ndarray]) -> tuple[float, np.ndarray]:
    total, moment = 0.0, np.zeros(2)
    for p in polys:
        q = np.roll(p, -1, axis=0)
        cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
        a = cross.sum() / 2
        total += a
        moment += ((p + q) * cross[:, None]).sum(axis=0) / 6
    return total, moment / total


def _drop_collinear(poly: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    keep = []
    n = len(poly)
    for i in range(n):
        a, b, c = poly[i - 1], poly[i], poly[(i + 1) % n]
        if abs((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])) > eps:
            keep.append(b)
    return np.array(keep)


# ====================================================================== dragged shapes (outlines in u, v)
#
# Each function returns (visual parts, collision parts) in arbitrary units; `_outline` scales them so the
# longer side of the bounding box is the VIMA footprint. Parts are convex, CCW, and tile the shape without
# overlap; a vertex of one part may lie on the edge of another (T-junctions are split when tracing outlines).

_STROKE = 0.2  # letter stroke width, in units of the letter height
_CHAMFER = 0.1  # cut on the outer corners of round letter parts (G, R), so they do not look like boxes


def _corner(u0: float, v0: float, s: float, cu: int, cv: int, c: float) -> np.ndarray:
    """An s x s corner square at (u0, v0) with its outer corner (direction cu, cv = +-1) cut by c."""
    square = _rect(u0, v0, u0 + s, v0 + s)
    out = []
    for pt in square:
        is_outer = (pt[0] == (u0 + s if cu > 0 else u0)) and (pt[1] == (v0 + s if cv > 0 else v0))
        if not is_outer:
            out.append(pt)
            continue
        # Replace the outer corner by two points c away along its two edges, in CCW order.
        along_u = pt - (cu * c, 0.0)
        along_v = pt - (0.0, cv * c)
        out.extend([along_u, along_v] if cu * cv < 0 else [along_v, along_u])
    return np.array(out, float)


def _letter_a():
    w, hw, top = 0.875, 0.2, 0.16  # width, horizontal width of a leg, flat apex width
    cx = w / 2
    vb, vt = 0.2, 0.38  # crossbar bottom and top

    def outer(v):  # outer edge of the left leg
        return (cx - top / 2) * v

    def inner(v):
        return hw + (cx - top / 2) * v

    vq = (cx - hw) / (cx - top / 2)  # where the two inner edges meet on the centre line
    left_low = _poly((0, 0), (hw, 0), (inner(vb), vb), (outer(vb), vb))
    bar = _poly((outer(vb), vb), (w - outer(vb), vb), (w - outer(vt), vt), (outer(vt), vt))
    left_up = _poly((outer(vt), vt), (inner(vt), vt), (cx, vq), (outer(vq), vq))
    apex = _poly((outer(vq), vq), (w - outer(vq), vq), (cx + top / 2, 1), (cx - top / 2, 1))
    parts = [left_low, _mirror_u(left_low, cx), bar, left_up, _mirror_u(left_up, cx), apex]
    return parts, parts


def _letter_e():
    w, s = 0.56, _STROKE  # VIMA's E is narrow: 0.56 of its height
    parts = [_rect(0, 0, s, 1), _rect(s, 1 - s, w, 1), _rect(s, 0.5 - s / 2, 0.96 * w, 0.5 + s / 2),
             _rect(s, 0, w, s)]
    return parts, parts


def _letter_g():
    w, s, c = 0.85, 0.175, 0.15  # VIMA's G is round: thin strokes, wide cuts at the corners
    bar_top = 0.5  # the inward spur's top; the gap of the G opens above it
    parts = [
        _corner(0, 1 - s, s, -1, 1, c), _rect(s, 1 - s, w, 1),  # top-left corner, top bar
        _rect(0, s, s, 1 - s),  # left side
        _corner(0, 0, s, -1, -1, c), _rect(s, 0, w - s, s), _corner(w - s, 0, s, 1, -1, c),  # bottom
        _rect(w - s, s, w, bar_top),  # right side, lower half
        _rect(0.45, bar_top - s, w - s, bar_top),  # spur
    ]
    return parts, parts


def _letter_m():
    w, s = 1.0, 0.23
    cx = w / 2
    vm_top, d = 0.45, 0.42  # where the diagonals meet on the centre line; their vertical thickness
    diag = _poly((s, 1), (s, 1 - d), (cx, vm_top - d), (cx, vm_top))
    parts = [_rect(0, 0, s, 1), _rect(w - s, 0, w, 1), diag, _mirror_u(diag, cx)]
    return parts, parts


def _letter_r():
    w, s, c = 0.74, 0.17, _CHAMFER
    vb = 0.42  # bottom of the bowl
    parts = [
        _rect(0, 0, s, 1),  # stem
        _rect(s, 1 - s, w - s, 1), _corner(w - s, 1 - s, s, 1, 1, c),  # bowl top
        _rect(w - s, vb + s, w, 1 - s),  # bowl right side
        _corner(w - s, vb, s, 1, -1, c), _rect(s, vb, w - s, vb + s),  # bowl bottom
        _poly((0.3, vb), (0.56, 0), (w, 0), (0.54, vb)),  # leg
    ]
    return parts, parts


def _letter_t():
    w, s = 1.0, 0.3  # VIMA's T is square with thick strokes
    parts = [_rect(0, 1 - s, w, 1), _rect(w / 2 - s / 2, 0, w / 2 + s / 2, 1 - s)]
    return parts, parts


def _letter_v():
    w, hw, bottom = 0.9, 0.2, 0.2
    cx = w / 2

    def outer(v):  # left edge of the left arm, from (0, 1) down to the flat bottom
        return (cx - bottom / 2) * (1 - v)

    def inner(v):
        return hw + (cx - bottom / 2) * (1 - v)

    vq = 1 - (cx - hw) / (cx - bottom / 2)
    left = _poly((outer(vq), vq), (cx, vq), (inner(1), 1), (outer(1), 1))
    foot = _poly((cx - bottom / 2, 0), (cx + bottom / 2, 0), (w - outer(vq), vq), (outer(vq), vq))
    parts = [left, _mirror_u(left, cx), foot]
    return parts, parts


def _cross():
    t = 0.25  # VIMA's plus sign is fat: arms half as wide as the span
    parts = [_rect(0, t, 1, 1 - t), _rect(t, 1 - t, 1 - t, 1), _rect(t, 0, 1 - t, t)]
    return parts, parts


def _diamond():
    parts = [_poly((0, -0.5), (0.4, 0), (0, 0.5), (-0.4, 0))]  # rhombus 5:4, long diagonal along v (world x)
    return parts, parts


def _triangle():
    # Equilateral, pointing up, so that it really has the 120 degree symmetry VIMA declares (VIMA's mesh is an
    # isosceles triangle as tall as wide; ours has its area)
    parts = [_regular(3, 1.0, math.pi / 2)]
    return parts, parts


def _hexagon():
    parts = [_regular(6, 1.0, 0.0)]
    return parts, parts


def _pentagon():
    parts = [_regular(5, 1.0, math.pi / 2)]
    return parts, parts


def _star():
    """Five points: a centre pentagon and one triangle per point (an exact convex partition)."""
    outer = _regular(5, 1.0, math.pi / 2)
    inner = _regular(5, 0.51, math.pi / 2 + math.pi / 5)  # inner corners between the points
    parts = [inner] + [_poly(inner[i], inner[i - 1], outer[i]) for i in range(5)]
    return parts, parts


def _clip(poly: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """The part of a convex CCW polygon where a u + b v <= c (Sutherland-Hodgman, one edge)."""
    out = []
    for p, q in zip(poly, np.roll(poly, -1, axis=0)):
        fp, fq = a * p[0] + b * p[1] - c, a * q[0] + b * q[1] - c
        if fp <= 0:
            out.append(p)
        if fp * fq < 0:
            out.append(p + fp / (fp - fq) * (q - p))
    return np.array(out)


def _flower():
    """Four round petals that overlap at the corners (as VIMA's, which fills 64 % of its box) around a square.

    Each petal is a disc through the centre cut to its quarter wedge (|v| <= u for the +u petal) beyond the square,
    so the pieces are convex and meet along the diagonals, where the outline has its notches."""
    a, r = 0.3, 0.52  # centre half-width; petal radius, the disc centred r from the centre
    disc = _regular(96, r, 0.0) + (r, 0.0)
    petal = _clip(_clip(_clip(disc, -1, 0, -a), -1, 1, 0), -1, -1, 0)
    petal[np.argmin(np.abs(petal - (a, -a)).sum(axis=1))] = (a, -a)  # exact corners, shared with the square
    petal[np.argmin(np.abs(petal - (a, a)).sum(axis=1))] = (a, a)
    parts = [_rect(-a, -a, a, a)] + [_rot90(petal, k) for k in range(4)]
    return parts, parts


def _heart():
    """Two lobes and a point; each half is the convex hull of a lobe (cut at the centre line) and the tip."""
    r, c, tip = 1.0, 0.8, -2.4  # lobe radius, lobe centre offset from the centre line, tip height
    centre = np.array([c, 0.0])
    to_tip = np.array([0.0, tip]) - centre
    dist = float(np.hypot(*to_tip))
    a_tangent = math.atan2(to_tip[1], to_tip[0]) + math.acos(r / dist)  # outer tangent from the tip
    a_cusp = math.atan2(math.sqrt(r * r - c * c), -c)  # the lobe meets the centre line at the top cusp
    arc = _arc(centre, r, a_tangent, a_cusp, 28)
    right = np.vstack([[(0.0, tip)], arc[:-1], [(0.0, math.sqrt(r * r - c * c))]])
    parts = [right, _mirror_u(right)]
    return parts, parts


def _l_block():
    t = 0.3  # arm thickness as a fraction of the arm length
    parts = [_rect(0, 0, t, 1), _rect(t, 0, 1, t)]
    return parts, parts


def _ring():
    """An annulus: 48 sectors for the look, 16 trapezoid sectors for physics."""
    r_out, r_in = 1.0, 0.42

    def sectors(n):
        o, i = _regular(n, r_out, 0.0), _regular(n, r_in, 0.0)
        return [_poly(i[k], o[k], o[(k + 1) % n], i[(k + 1) % n]) for k in range(n)]

    return sectors(48), sectors(16)


def _round():
    return [_regular(48, 1.0, 0.0)], [_regular(32, 1.0, 0.0)]


def _square_block():
    parts = [_rect(-0.5, -0.5, 0.5, 0.5)]
    return parts, parts


# VIMA-Bench scales its kit meshes (about 20 units across and 20 units thick) by 0.003 k in x, y and by
# 0.001 k / 1.1 in z, for a shape of scale factor k: they render about 0.06 k across and 0.018 k thick. Its
# size_range (0.08 k x 0.08 k x 0.02 k) is only the room it reserves when placing them (VIMA_NOMINAL_SIZE).
_KIT_UNIT_XY = 0.003
_KIT_UNIT_Z = 0.001 / 1.1
_KIT_THICKNESS_UNITS = 20

# name: (builder, VIMA scale factor k, longer side of the footprint in VIMA mesh units)
_DRAGGED: dict[str, tuple[Callable, float, float]] = {
    "letter A": (_letter_a, 1.8, 19),  # VIMA's letters are 19 units tall
    "letter E": (_letter_e, 1.8, 19),
    "letter G": (_letter_g, 1.8, 19),
    "letter M": (_letter_m, 1.7, 19),
    "letter R": (_letter_r, 1.8, 19),
    "letter T": (_letter_t, 1.8, 20),
    "letter V": (_letter_v, 1.8, 19),
    "cross": (_cross, 1.6, 20),
    "diamond": (_diamond, 1.6, 25),  # 25 x 20 units
    "triangle": (_triangle, 1.6, 21.49),  # side 21.49 units: the 200 units^2 of VIMA's
    "flower": (_flower, 1.8, 20),
    "heart": (_heart, 1.8, 20),
    "hexagon": (_hexagon, 1.8, 20),  # VIMA's size range spans k = 1.6-1.8; its mesh is scaled by 1.8
    "pentagon": (_pentagon, 1.8, 19.02),  # circumradius 10 units
    "L-shaped block": (_l_block, 1.6, 20),
    "ring": (_ring, 1.6, 20),
    "round": (_round, 1.6, 20),
    "star": (_star, 1.8, 20),
}

# Quarter turns (counter-clockwise seen from above) from our upright drawing to the way VIMA's mesh lies at yaw 0:
# its letters lie on their right side (the T on its head), its triangle and pentagon point to -y, its star to +x.
# VIMA shows object prompt assets turned +90 degrees, which stands most letters upright again.
_TURNS = {**{f"letter {c}": 3 for c in "AEGMRV"}, "letter T": 2, "triangle": 1, "pentagon": 1, "star": 2,
          "heart": 3, "L-shaped block": 3}

# name: (footprint x, footprint y, height, mass). VIMA's block and shorter block weigh 0.01 kg, its small
# block 0.001 kg: we give the two blocks the dragged objects' 0.1 kg (they are picked and stacked like them)
# and the swept small block 0.01 kg (light, yet not so light that the solver jitters against the spatula).
_BOXES: dict[str, tuple[float, float, float, float]] = {
    "block": (0.07, 0.07, 0.07, 0.1),
    "shorter block": (0.07, 0.07, 0.03, 0.1),
    "small block": (0.03, 0.03, 0.03, 0.01),
}


def _outline(name: str) -> _Outline:
    if name in _DRAGGED:
        build, k, units = _DRAGGED[name]
        visual, collision = build()
        footprint, height = _KIT_UNIT_XY * k * units, _KIT_UNIT_Z * k * _KIT_THICKNESS_UNITS
    else:
        sx, sy, height, _ = _BOXES[name]
        visual, collision = _square_block()
        footprint = max(sx, sy)
    return _Outline(visual, collision, footprint, height)


def _place_outline(outline: _Outline, name: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Scale to the footprint, put the area centroid at the origin, turn (u, v) into world (-v, u), then turn
    the shape as VIMA's mesh lies (exact quarter turns, so shared edges stay bit-equal)."""
    pts = np.vstack(outline.visual)
    extent = pts.max(axis=0) - pts.min(axis=0)
    if name in _BOXES:  # boxes: scale each axis (world x = -v, y = u)
        sx, sy, _, _ = _BOXES[name]
        scale = np.array([sy, sx]) / extent
    else:
        scale = np.full(2, outline.footprint / extent.max())
    _, centroid = _area_centroid([p * scale for p in outline.visual])

    def place(poly):
        q = poly * scale - centroid
        return _rot90(np.stack([-q[:, 1], q[:, 0]], axis=1), _TURNS.get(name, 0))

    return [place(p) for p in outline.visual], [place(p) for p in outline.collision]


# ============================================================================ texture coordinates
#
# Where the texture image lands on each shape, as on VIMA's meshes (read from their texture coordinates), so a
# pattern shows at the same scale, turn and place on our shape as on VIMA's. Two kinds:
# - kit shapes (the dragged ones) and VIMA's meshed bases: one planar projection over the whole top, the image
#   repeating every `period` metres, its u axis turned to `angle` (degrees from world +x at yaw 0; v is u turned
#   +90 degrees), (u, v) = `centre_uv` at the centre of the shape's box. A kit shape shows about a third of the
#   image across; walls continue the image along the perimeter and up the height.
# - boxes (VIMA's blocks, and the bars of its container, square, three-sided rectangle and line are URDF boxes):
#   TinyRenderer gives each box face one corner quarter of the image; every box-like piece here does the same.


@dataclass(frozen=True)
class _Planar:
    angle: float  # degrees
    period_u: float  # metres
    period_v: float
    centre_uv: tuple[float, float]
    walls_from_above: bool = False  # walls take the caps' projection too (a bowl's flared wall continues its inside)

    def cap(self, xy: np.ndarray, centre: np.ndarray) -> np.ndarray:
        a = math.radians(self.angle)
        d = xy - centre
        along_u = d @ np.array([math.cos(a), math.sin(a)])
        along_v = d @ np.array([-math.sin(a), math.cos(a)])
        uv = np.stack([self.centre_uv[0] + along_u / self.period_u, self.centre_uv[1] + along_v / self.period_v],
                      axis=1)
        return np.clip(uv, 0.0, 1.0)  # VIMA's caps lie inside the image; rounding must not wrap them

    def wall(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        """One wall face: `s` metres along it, `z` metres up. Like VIMA's, each wall is its own patch of the image
        at the cap's scale, kept inside the image."""
        u, v = s / self.period_u, z / self.period_v
        u0 = np.clip(self.centre_uv[0] - (u.max() + u.min()) / 2, -u.min(), 1 - u.max())
        v0 = np.clip(self.centre_uv[1] - (v.max() + v.min()) / 2, -v.min(), 1 - v.max())
        return np.stack([u + u0, v + v0], axis=1)


class _BoxFaces:
    """TinyRenderer's box: the top shows the image's columns 3/4-1 along +x and rows 3/4-1 along +y (texture v
    0.25-0; v counts up from the image's bottom row); a side shows columns 0-1/4 from its top edge down and rows
    1/2-3/4 along its length."""

    @staticmethod
    def cap(xy: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        t = (xy - lo) / (hi - lo)
        return np.stack([0.75 + 0.25 * t[:, 0], 0.25 * (1 - t[:, 1])], axis=1)

    @staticmethod
    def wall(s_frac: np.ndarray, z_frac: np.ndarray) -> np.ndarray:
        return np.stack([0.25 * (1 - z_frac), 0.5 - 0.25 * s_frac], axis=1)


# Kit shapes: (angle, period along u and along v in VIMA mesh units, (u, v) at the box centre). A mesh unit is
# 0.003 k m for a shape of VIMA scale factor k (0.0054 m for k = 1.8).
_KIT_TEXTURE: dict[str, tuple[float, float, float, tuple[float, float]]] = {
    "letter A": (180, 52.5, 52.5, (0.54, 0.54)), "letter E": (180, 54.2, 54.2, (0.29, 0.54)),
    "letter G": (0, 59.4, 59.4, (0.38, 0.16)), "letter M": (180, 60.0, 60.0, (0.45, 0.49)),
    "letter R": (180, 57.8, 57.8, (0.44, 0.16)), "letter T": (-90, 60.0, 60.0, (0.17, 0.5)),
    "letter V": (180, 51.5, 51.5, (0.15, 0.57)), "cross": (-90, 60.0, 60.0, (0.17, 0.17)),
    "diamond": (-129, 47.6, 47.6, (0.84, 0.61)), "triangle": (-153, 55.8, 55.8, (0.56, 0.64)),
    "flower": (-45, 45.4, 45.4, (0.19, 0.56)), "heart": (90, 78.8, 34.3, (0.46, 0.28)),
    "hexagon": (-120, 40.0, 40.0, (0.72, 0.75)), "pentagon": (-126, 58.9, 58.9, (0.49, 0.17)),
    "L-shaped block": (90, 60.0, 60.0, (0.17, 0.5)), "ring": (-76, 60.0, 60.0, (0.17, 0.5)),
    "round": (-76, 48.2, 48.2, (0.21, 0.62)), "star": (-36, 47.1, 47.1, (0.67, 0.23)),
}
# VIMA's meshed bases, in metres: the frame shows 0.28 of the image across, the pallet about 0.4, the bowl a fifth
# (one to three broad bands of a stripe or swirl across its 0.2 m rim, as VIMA's shows them).
_BASE_TEXTURE: dict[str, _Planar] = {
    "frame": _Planar(180, 0.643, 0.643, (0.14, 0.14)),
    "pallet": _Planar(180, 0.537, 0.407, (0.41, 0.21)),
    "bowl": _Planar(180, 1.0, 1.0, (0.3, 0.3), walls_from_above=True),  # off the swirls' hub: broad arms
    "pan": _Planar(180, 0.48, 0.48, (0.5, 0.5)),
}
_BOX_PIECES = ("container", "square", "three-sided rectangle", "line")


def _kit_texture(name: str) -> _Planar:
    angle, pu, pv, centre = _KIT_TEXTURE[name]
    unit = _KIT_UNIT_XY * _DRAGGED[name][1]
    return _Planar(angle, pu * unit, pv * unit, centre)


# ============================================================================ extrusion


def _snap(polys: list[np.ndarray], eps: float) -> list[np.ndarray]:
    """Merge vertices closer than eps into one representative, so shared edges match exactly."""
    reps: list[np.ndarray] = []
    out = []
    for poly in polys:
        q = poly.copy()
        for i, pt in enumerate(poly):
            for r in reps:
                if abs(r[0] - pt[0]) < eps and abs(r[1] - pt[1]) < eps:
                    q[i] = r
                    break
            else:
                reps.append(pt.copy())
        out.append(q)
    return out


def _refine(polys: list[np.ndarray], eps: float = 1e-9) -> tuple[list[np.ndarray], list[tuple]]:
    """Split every part edge at the vertices of other parts lying on it (T-junctions).

    Returns the refined parts and the outline: the directed sub-edges (a, b) no other part runs as (b, a).
    Because parts are CCW, outline edges run CCW around the shape and clockwise around its holes.
    """
    polys = _snap(polys, eps)
    allpts = np.unique(np.vstack(polys), axis=0)
    refined = []
    for poly in polys:
        new = []
        for i in range(len(poly)):
            a, b = poly[i], poly[(i + 1) % len(poly)]
            new.append(a)
            d = b - a
            length2 = float(d @ d)
            rel = allpts - a
            t = rel @ d / length2
            dist = np.abs(d[0] * rel[:, 1] - d[1] * rel[:, 0]) / math.sqrt(length2)
            on_edge = (t > eps) & (t < 1 - eps) & (dist < eps)
            for k in np.argsort(t[on_edge], kind="stable"):
                new.append(allpts[on_edge][k])
        refined.append(np.array(new))

    def key(pt):
        return (float(pt[0]), float(pt[1]))

    directed = Counter()
    edges = []
    for poly in refined:
        for i in range(len(poly)):
            a, b = key(poly[i]), key(poly[(i + 1) % len(poly)])
            directed[(a, b)] += 1
            edges.append((a, b))
    outline = [(a, b) for a, b in edges if directed[(b, a)] == 0]
    return refined, outline


def _loops(edges: list[tuple]) -> list[list[tuple]]:
    """Chain directed outline edges into closed loops (in a deterministic order)."""
    by_start: dict[tuple, list[tuple]] = {}
    for e in edges:
        by_start.setdefault(e[0], []).append(e)
    used: set[tuple] = set()
    loops = []
    for e in edges:
        if e in used:
            continue
        loop, cur = [], e
        while cur is not None and cur not in used:
            used.add(cur)
            loop.append(cur)
            nxt = [f for f in by_start.get(cur[1], []) if f not in used]
            cur = nxt[0] if nxt else None
        loops.append(loop)
    return loops


def _extrude(parts: list[np.ndarray], height: float, texture: _Planar | None) -> list[tuple]:
    """Visual triangles of a flat shape: top and bottom caps (a fan per convex part) and the side walls.

    `texture` places the image as on VIMA's kit mesh; None: as on a box (the blocks)."""
    refined, outline = _refine(parts)
    lo, hi = np.vstack(parts).min(axis=0), np.vstack(parts).max(axis=0)
    centre = (lo + hi) / 2

    def cap_uv(pts):
        return _BoxFaces.cap(pts, lo, hi) if texture is None else texture.cap(pts, centre)

    z0, z1 = -height / 2, height / 2
    tris = []
    up, down = np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])
    for poly in refined:
        # A fan from the centre (not from a corner) never makes a degenerate triangle at a T-junction vertex.
        middle = poly.mean(axis=0)
        for i in range(len(poly)):
            a, b = poly[i], poly[(i + 1) % len(poly)]
            tri2 = np.array([middle, a, b])
            uv = cap_uv(tri2)
            tris.append((np.column_stack([tri2, np.full(3, z1)]), uv, up))
            tris.append((np.column_stack([tri2[::-1], np.full(3, z0)]), uv[::-1], down))
    for loop in _loops(outline):
        for a, b in loop:
            length = math.dist(a, b)
            if texture is None:
                uv = _BoxFaces.wall(np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0]))
            else:
                uv = texture.wall(np.array([0.0, length, length, 0.0]), np.array([0.0, 0.0, height, height]))
            d = np.subtract(b, a) / length
            normal = np.array([d[1], -d[0], 0.0])  # outward for a CCW edge
            pa0, pb0, pb1, pa1 = (a[0], a[1], z0), (b[0], b[1], z0), (b[0], b[1], z1), (a[0], a[1], z1)
            tris.append((np.array([pa0, pb0, pb1]), uv[[0, 1, 2]], normal))
            tris.append((np.array([pa0, pb1, pa1]), uv[[0, 2, 3]], normal))
    return tris


# ============================================================================ solids (bases, sweep parts)


def _loft(bottom: np.ndarray, z0: float, top: np.ndarray, z1: float) -> _Solid:
    """The solid between two convex CCW polygons with corresponding vertices (planar side faces assumed)."""
    n = len(bottom)
    verts = np.vstack([np.column_stack([bottom, np.full(n, z0)]), np.column_stack([top, np.full(n, z1)])])
    faces = [tuple(range(n - 1, -1, -1)), tuple(range(n, 2 * n))]
    faces += [(i, (i + 1) % n, n + (i + 1) % n, n + i) for i in range(n)]
    return _Solid(verts, faces)


def _prism(poly: np.ndarray, z0: float, z1: float) -> _Solid:
    poly = _drop_collinear(poly)
    return _loft(poly, z0, poly, z1)


def _box(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float) -> _Solid:
    return _prism(np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)], float), z0, z1)


def _solids_visual(solids: list[_Solid], texture: _Planar | None) -> list[tuple]:
    """Visual triangles of a union of convex solids: every face of every solid, flat shaded.

    Faces where two solids touch stay in the mesh; they are hidden inside and cost little. With a `texture`
    (VIMA's meshed bases) faces that look mostly up or down take its planar projection and walls continue it;
    without one, each solid is textured as a TinyRenderer box of its own extent (VIMA builds those bases of boxes).
    """
    allv = np.vstack([s.verts for s in solids])
    centre = (allv.min(axis=0)[:2] + allv.max(axis=0)[:2]) / 2
    tris = []
    for solid in solids:
        lo, hi = solid.verts.min(axis=0), solid.verts.max(axis=0)
        for face in solid.faces:
            pts = solid.verts[list(face)]
            normal = np.zeros(3)
            for i in range(len(pts)):  # Newell's method: robust for any planar polygon
                a, b = pts[i], pts[(i + 1) % len(pts)]
                normal += ((a[1] - b[1]) * (a[2] + b[2]), (a[2] - b[2]) * (a[0] + b[0]),
                           (a[0] - b[0]) * (a[1] + b[1]))
            normal /= np.linalg.norm(normal)
            axis = 1 if abs(normal[0]) >= abs(normal[1]) else 0  # a wall's main horizontal axis
            if abs(normal[2]) > 0.5 or (texture is not None and texture.walls_from_above):  # floors, decks
                uv = _BoxFaces.cap(pts[:, :2], lo[:2], hi[:2]) if texture is None else texture.cap(pts[:, :2], centre)
            elif texture is None:
                uv = _BoxFaces.wall((pts[:, axis] - lo[axis]) / (hi[axis] - lo[axis]),
                                    (pts[:, 2] - lo[2]) / (hi[2] - lo[2]))
            else:
                uv = texture.wall(pts[:, axis] - centre[axis], pts[:, 2] - allv[:, 2].min())
            for i in range(1, len(pts) - 1):
                tris.append((pts[[0, i, i + 1]], uv[[0, i, i + 1]], normal))
    return tris


def _sector_wall(a0: float, a1: float, r_out, z0: float, z1: float, thickness: float) -> _Solid:
    """One sector [a0, a1] of a (possibly flared) round wall; r_out(z) is the outer radius at height z."""

    def quad(z):
        ro, ri = r_out(z), r_out(z) - thickness
        return np.array([(ro * math.cos(a0), ro * math.sin(a0)), (ro * math.cos(a1), ro * math.sin(a1)),
                         (ri * math.cos(a1), ri * math.sin(a1)), (ri * math.cos(a0), ri * math.sin(a0))])

    return _loft(quad(z0), z0, quad(z1), z1)


def _round_dish(radius_top: float, radius_bottom: float, height: float, wall: float, floor: float,
                sectors: int) -> list[_Solid]:
    """Floor plate and a ring of flared wall sectors (bowl, pan); the floor's rim meets the walls' inside."""
    z0, z1 = -height / 2, height / 2

    def r_out(z):
        return radius_bottom + (radius_top - radius_bottom) * (z - z0) / height

    angles = 2 * math.pi * np.arange(sectors + 1) / sectors
    floor_r = r_out(z0 + floor) - wall
    solids = [_prism(_regular(sectors, floor_r, 0.0), z0, z0 + floor)]
    solids += [_sector_wall(angles[k], angles[k + 1], r_out, z0, z1, wall) for k in range(sectors)]
    return solids


def _bowl(collision: bool) -> list[_Solid]:
    """Round: 0.2 m across the rim, 0.065 m high (VIMA's bowl), walls flaring out from a 0.14 m foot."""
    return _round_dish(0.1, 0.07, 0.065, wall=0.005, floor=0.005, sectors=16 if collision else 32)


def _pan(collision: bool) -> list[_Solid]:
    """A 0.17 m dish, 0.03 m high, with a straight handle along +x to 0.21 m from its centre (VIMA's frying pan).

    The origin is the dish centre, so the bounding box spans x in [-0.085, 0.21]."""
    h = 0.03
    solids = _round_dish(0.085, 0.077, h, wall=0.005, floor=0.004, sectors=16 if collision else 32)
    solids.append(_box(0.079, -0.01, 0.21, 0.01, h / 2 - 0.008, h / 2))  # handle, overlapping the rim
    return solids


def _container(collision: bool) -> list[_Solid]:
    """An open box as VIMA's of the mean size: 2 mm walls centred on the edges of a 0.16 m floor (VIMA draws each
    side from 0.15-0.17), so 0.162 m outside; walls 0.05 / 1.1 high. Floor and 4 walls."""
    a, h, t = 0.081, 0.045, 0.002
    z0, z1 = -h / 2, h / 2
    return [
        _box(-a, -a, a, a, z0, z0 + t),  # floor
        _box(-a, a - t, a, a, z0 + t, z1), _box(-a, -a, a, -a + t, z0 + t, z1),  # walls at +-y, full length
        _box(a - t, -a + t, a, a - t, z0 + t, z1), _box(-a, -a + t, -a + t, a - t, z0 + t, z1),  # +-x
    ]


def _border(outer_x: float, outer_y: float, width: float, height: float) -> list[_Solid]:
    """A flat rectangular border as four bars that do not overlap."""
    ax, ay, z0, z1 = outer_x / 2, outer_y / 2, -height / 2, height / 2
    return [
        _box(-ax, ay - width, ax, ay, z0, z1), _box(-ax, -ay, ax, -ay + width, z0, z1),
        _box(ax - width, -ay + width, ax, ay - width, z0, z1),
        _box(-ax, -ay + width, -ax + width, ay - width, z0, z1),
    ]


_FLAT = 0.002  # thickness of the flat markers (VIMA draws them 1-2 mm thick)


def _frame(collision: bool) -> list[_Solid]:
    """VIMA's zone: a 0.18 m square outline with a 9 mm border (VIMA reserves 0.225 m for it when placing)."""
    return _border(0.18, 0.18, 0.009, _FLAT)


def _square(collision: bool) -> list[_Solid]:
    """VIMA's square: four 0.2 m x 0.04 m bars centred on the sides of a 0.2 m square, so 0.24 m outside and
    0.16 m inside, and, the bars being only as long as the square's side, a 0.02 m notch at each outer corner
    (VIMA's bars overlap at the inner corners; ours have the same outline without coplanar faces: each bar along
    y is an outer strip as long as VIMA's and an inner one that stops where the bars along x begin)."""
    a, w, z0, z1 = 0.1, 0.04 / 2, -_FLAT / 2, _FLAT / 2
    solids = [_box(-a, a - w, a, a + w, z0, z1), _box(-a, -a - w, a, -a + w, z0, z1)]  # along x, at y = +-0.1
    for side in (1, -1):  # along y, at x = +-0.1
        outer, inner = sorted((side * a, side * (a + w))), sorted((side * (a - w), side * a))
        solids += [_box(outer[0], -a, outer[1], a, z0, z1), _box(inner[0], -a + w, inner[1], a - w, z0, z1)]
    return solids


def _pallet(collision: bool) -> list[_Solid]:
    """0.21 x 0.176 x 0.026, as VIMA's: seven slats along y on top (the outer ones wider) with 12.5 mm gaps that
    show the table, three thin stringers along x, the same slats again below."""
    sx, sy, h = 0.21, 0.176, 0.026
    deck, outer, inner, gap, stringer = 0.003, 0.024, 0.0175, 0.0125, 0.008
    z0, z1 = -h / 2, h / 2
    widths = [outer] + [inner] * 5 + [outer]
    solids = []
    x = -sx / 2
    for w in widths:
        solids.append(_box(x, -sy / 2, x + w, sy / 2, z1 - deck, z1))
        solids.append(_box(x, -sy / 2, x + w, sy / 2, z0, z0 + deck))
        x += w + gap
    for y in (-sy / 2 + stringer / 2, 0.0, sy / 2 - stringer / 2):
        solids.append(_box(-sx / 2, y - stringer / 2, sx / 2, y + stringer / 2, z0 + deck, z1 - deck))
    return solids


BAND = 0.04  # width of the bands of the square and the three-sided rectangle, at every size (VIMA's)


def _three_sided_rectangle(collision: bool, width: float = 0.2, depth: float = 0.2) -> list[_Solid]:
    """The sweep zone: three bands, BAND wide, centred on three sides of a `width` (x) by `depth` (y) rectangle,
    OPEN TOWARD +y (as VIMA's). Each band is as long as its side of the centre line, as VIMA's boxes.

    The origin is the centre of the centre-line rectangle. VIMA gives the zone no collision at all; ours has flat
    2 mm pieces, which the sweep tasks make non-colliding."""
    bx, by, w, z = width / 2, depth / 2, BAND / 2, _FLAT / 2
    return [
        _box(-bx, -by - w, bx, -by + w, -z, z),  # closed side at -y
        _box(-bx - w, -by + w, -bx + w, by, -z, z), _box(bx - w, -by + w, bx + w, by, -z, z),  # sides
        _box(-bx - w, -by, -bx, -by + w, -z, z), _box(bx, -by, bx + w, -by + w, -z, z),  # where sides meet it
    ]


def _line(collision: bool) -> list[_Solid]:
    """The sweep constraint: a flat bar 0.25 m along x, 0.04 m wide (VIMA's size; no collision there)."""
    return [_box(-0.125, -0.02, 0.125, 0.02, -_FLAT / 2, _FLAT / 2)]


# name: (builder(collision) -> solids, category, symmetry, profile)
_SOLIDS: dict[str, tuple[Callable[[bool], list[_Solid]], str, float, str | None]] = {
    "bowl": (_bowl, "base", CIRCULAR_SYMMETRY, "circle-like"),
    "frame": (_frame, "base", math.pi / 2, "square-like"),
    "container": (_container, "base", math.pi / 2, "square-like"),
    "square": (_square, "base", math.pi / 2, "square-like"),
    "pallet": (_pallet, "base", math.pi, "square-like"),
    "pan": (_pan, "base", NO_SYMMETRY, "circle-like"),
    "three-sided rectangle": (_three_sided_rectangle, "sweep", NO_SYMMETRY, None),
    "line": (_line, "sweep", math.pi, None),
}

_SYMMETRY = {
    "cross": math.pi, "diamond": math.pi, "triangle": 2 * math.pi / 3, "flower": math.pi / 2,
    "hexagon": math.pi / 3, "pentagon": 2 * math.pi / 5, "star": 2 * math.pi / 5,
    "ring": CIRCULAR_SYMMETRY, "round": CIRCULAR_SYMMETRY,
    # VIMA writes pi/4 for the blocks (a known bug)
    "block": math.pi / 2, "shorter block": math.pi / 2, "small block": math.pi / 2,
}
_PROFILE = {"block": "square-like", "shorter block": "square-like",
            "ring": "circle-like", "round": "circle-like"}


# ============================================================================ registry


@cache
def _geometry(name: str) -> _Geometry:
    if name in _SOLIDS:
        build = _SOLIDS[name][0]
        return _Geometry(_solids_visual(build(False), None if name in _BOX_PIECES else _BASE_TEXTURE[name]),
                         build(True))
    outline = _outline(name)
    visual, collision = _place_outline(outline, name)
    h = outline.height
    texture = _kit_texture(name) if name in _DRAGGED else None
    return _Geometry(_extrude(visual, h, texture), [_prism(poly, -h / 2, h / 2) for poly in collision])


def _extent(geometry: _Geometry) -> tuple[float, float, float]:
    pts = np.vstack([s.verts for s in geometry.pieces])
    return tuple(round(float(e), 6) for e in pts.max(axis=0) - pts.min(axis=0))


def _make_specs() -> dict[str, ShapeSpec]:
    specs = {}
    for name in _DRAGGED:
        specs[name] = ShapeSpec(name, "dragged", _extent(_geometry(name)), _SYMMETRY.get(name, NO_SYMMETRY),
                                _PROFILE.get(name), 0.1)
    for name, (_, _, _, mass) in _BOXES.items():
        specs[name] = ShapeSpec(name, "box", _extent(_geometry(name)), _SYMMETRY[name],
                                _PROFILE.get(name), mass)
    for name, (_, category, symmetry, profile) in _SOLIDS.items():
        specs[name] = ShapeSpec(name, category, _extent(_geometry(name)), symmetry, profile, 0.0)
    return specs


SHAPES: dict[str, ShapeSpec] = _make_specs()

# VIMA-Bench's size_range for each shape: the extent it reserves when it samples a free spot (and the "size"
# it records), larger than what it renders for kit shapes and the frame. Dragged: (0.08 k, 0.08 k, 0.02 k).
VIMA_NOMINAL_SIZE: dict[str, tuple[float, float, float]] = {
    **{name: (round(0.08 * k, 6), round(0.08 * k, 6), round(0.02 * k, 6))
       for name, (_, k, _) in _DRAGGED.items()},
    "block": (0.07, 0.07, 0.07), "shorter block": (0.07, 0.07, 0.03), "small block": (0.03, 0.03, 0.03),
    "bowl": (0.17, 0.17, 0.0), "frame": (0.225, 0.225, 0.0), "container": (0.16, 0.16, 0.05),  # 0.15-0.17
    "square": (0.2, 0.04, 0.001), "pallet": (0.21, 0.175, 0.035), "pan": (0.16, 0.24, 0.03),
    "three-sided rectangle": (0.2, 0.2, 0.0), "line": (0.25, 0.04, 0.001),
}


HEIGHTMAP_PIXEL = 0.003125  # m: the pixel of the heightmap VIMA-Bench samples free spots on


def edge_room(shape: str, scale=1.0) -> float:
    """How far from the workspace's sides VIMA-Bench keeps an object's centre: its free-space mask, bordered by
    one occupied pixel, is eroded by a square of the size_range diagonal (in whole heightmap pixels), so the centre
    keeps half of it plus that pixel. It narrows VIMA's spread of objects (x std 0.090 m, y 0.233 m)."""
    sx, sy = (scale, scale) if np.isscalar(scale) else tuple(scale)[:2]
    nominal = VIMA_NOMINAL_SIZE[shape]
    side = round(math.hypot(nominal[0] * sx, nominal[1] * sy) / HEIGHTMAP_PIXEL)
    return (side / 2 + 1) * HEIGHTMAP_PIXEL


# ============================================================================ files


def cache_dir() -> Path:
    """Folder of the generated shapes files (see vimagen.cache.asset_dir)."""
    return asset_dir("shapes", ASSET_VERSION, __file__)


def _num(x: float) -> str:
    return f"{round(float(x), 6) + 0.0:.6f}"  # + 0.0 turns -0.0 into 0.0: same bytes for the same shape


def _visual_obj(name: str, tris: list[tuple]) -> str:
    index: dict[str, dict[str, int]] = {"v": {}, "vt": {}, "vn": {}}
    faces = []

    def ref(kind: str, values) -> int:
        line = f"{kind} " + " ".join(_num(x) for x in values)
        return index[kind].setdefault(line, len(index[kind]) + 1)

    for pts, uvs, normal in tris:
        n = ref("vn", normal)
        faces.append("f " + " ".join(f"{ref('v', p)}/{ref('vt', t)}/{n}" for p, t in zip(pts, uvs)))
    head = [f"# vimagen shapes v{ASSET_VERSION}: {name} (visual mesh, generated)", f"o {_slug(name)}"]
    body = [*index["v"], *index["vt"], *index["vn"], *faces]
    return "\n".join(head + body) + "\n"


def _collision_obj(name: str, pieces: list[_Solid]) -> str:
    lines = [f"# vimagen shapes v{ASSET_VERSION}: {name} (collision, one convex piece per o block)"]
    base = 1
    for k, solid in enumerate(pieces):
        lines.append(f"o piece_{k:02d}")
        lines += ["v " + " ".join(_num(x) for x in v) for v in solid.verts]
        for face in solid.faces:
            for i in range(1, len(face) - 1):
                lines.append(f"f {base + face[0]} {base + face[i]} {base + face[i + 1]}")
        base += len(solid.verts)
    return "\n".join(lines) + "\n"


def _slug(name: str) -> str:
    return name.replace(" ", "_").replace("-", "_")


def _write_atomic(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:  # the cache is shared by every worker: readers see the complete file or none
        tmp.write_text(text, encoding="ascii", newline="\n")


def write_shape(name: str, folder: Path) -> ShapeAsset:
    """Write the two OBJ files of `name` into `folder` (always, overwriting) and return the asset."""
    spec = _spec(name)
    folder.mkdir(parents=True, exist_ok=True)
    geometry = _geometry(name)
    visual, collision = folder / f"{_slug(name)}.obj", folder / f"{_slug(name)}_collision.obj"
    _write_atomic(visual, _visual_obj(name, geometry.visual_triangles))
    _write_atomic(collision, _collision_obj(name, geometry.pieces))
    return ShapeAsset(spec, visual, collision)


def _spec(name: str) -> ShapeSpec:
    if name not in SHAPES:
        raise ValueError(f"unknown shape {name!r}; valid names: {', '.join(sorted(SHAPES))}")
    return SHAPES[name]


# VIMA draws the three-sided rectangle's bands BAND wide at every size, so a scaled one gets a mesh of its own.
_SIZED: dict[str, Callable[..., list[_Solid]]] = {"three-sided rectangle": _three_sided_rectangle}


def sized_asset(name: str, scale: tuple[float, float, float]) -> tuple[ShapeAsset, tuple[float, float, float]]:
    """The files of `name` drawn at `scale` (times its nominal size, per axis) and the meshScale to load them with.

    Most shapes scale one mesh; those whose parts keep their width at every size (the three-sided rectangle's
    bands) get a mesh made for that size, loaded unscaled in x and y. The returned spec's size is the real one.
    """
    scale = tuple(float(k) for k in scale)
    if name not in _SIZED or (abs(scale[0] - 1) < 1e-9 and abs(scale[1] - 1) < 1e-9):
        return shape_asset(name), scale
    return _sized_asset(name, round(scale[0], 6), round(scale[1], 6)), (1.0, 1.0, scale[2])


@cache
def _sized_asset(name: str, kx: float, ky: float) -> ShapeAsset:
    build = _SIZED[name]
    width, depth = 0.2 * kx, 0.2 * ky  # the centre-line rectangle, 0.2 m square at scale 1
    solids = build(False, width, depth)
    geometry = _Geometry(_solids_visual(solids, None), build(True, width, depth))
    spec = dataclasses.replace(SHAPES[name], size=_extent(geometry))
    slug = f"{_slug(name)}_{kx:.6f}x{ky:.6f}"
    folder = cache_dir()
    visual, collision = folder / f"{slug}.obj", folder / f"{slug}_collision.obj"
    if not (visual.exists() and collision.exists()):
        folder.mkdir(parents=True, exist_ok=True)
        _write_atomic(visual, _visual_obj(name, geometry.visual_triangles))
        _write_atomic(collision, _collision_obj(name, geometry.pieces))
    return ShapeAsset(spec, visual, collision)


@cache
def shape_asset(name: str) -> ShapeAsset:
    """The files of `name` in ``cache_dir()``, generated on first use.

    Raises:
        ValueError: `name` is not one of ``SHAPES``.
    """
    spec = _spec(name)
    folder = cache_dir()
    visual, collision = folder / f"{_slug(name)}.obj", folder / f"{_slug(name)}_collision.obj"
    if visual.exists() and collision.exists():
        return ShapeAsset(spec, visual, collision)
    return write_shape(name, folder)


def piece_count(name: str) -> int:
    """Number of convex collision pieces of `name` (for reports and tests)."""
    _spec(name)
    return len(_geometry(name).pieces)
