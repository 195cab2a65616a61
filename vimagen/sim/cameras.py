"""VIMA's two 256x128 cameras and their published pixel mapping.

VIMA looks at the table from very far away through a narrow field of view, so the images are near-orthographic.
We place each camera 1000 m away and give it an off-centre frustum chosen so that points on the table land where
the published mapping says (tests check within 1 pixel):

    front: column = (y + 0.5) * 251 + 3, row = (x - 0.25) * 178 + 34   (45 degrees, from the +x side)
    top:   column = (y + 0.5) * 251 + 2, row = (x - 0.25) * 252 + 1    (straight down)
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import pybullet as p

WIDTH, HEIGHT = 256, 128
_DISTANCE = 1000.0
_TARGET = (0.5, 0.0, 0.0)


@dataclass(frozen=True)
class Camera:
    """A camera by the affine map from table (x, y) to continuous pixel coordinates (column, row)."""

    name: str
    col_scale: float  # pixels per metre of y
    col_offset: float  # column of y = -0.5
    row_scale: float  # pixels per metre of x (on the table plane)
    row_offset: float  # row of x = 0.25
    elevation: float  # radians above the horizon of the viewing direction

    def pixel(self, x: float, y: float) -> tuple[float, float]:
        """Continuous (column, row) of the table point (x, y); the pixel is their floor."""
        return (y + 0.5) * self.col_scale + self.col_offset, (x - 0.25) * self.row_scale + self.row_offset

    def table_point(self, col: float, row: float) -> tuple[float, float]:
        """Inverse of `pixel` for points on the table (z = 0)."""
        return (row - self.row_offset) / self.row_scale + 0.25, (col - self.col_offset) / self.col_scale - 0.5

    @cached_property
    def view_matrix(self) -> tuple:
        ce, se = math.cos(self.elevation), math.sin(self.elevation)
        eye = (_TARGET[0] + _DISTANCE * ce, _TARGET[1], _TARGET[2] + _DISTANCE * se)
        up = (-se, 0.0, ce)  # image up: toward the robot (and up, for the front camera)
        return p.computeViewMatrix(eye, _TARGET, up)

    @cached_property
    def projection_matrix(self) -> tuple:
        # Image-plane extents (metres at the target's distance) that realise the affine map. Rows: a table
        # displacement dx moves sin(elevation) * dx in the image plane. The half-pixel shifts centre pixels.
        plane_row_scale = self.row_scale / math.sin(self.elevation)
        col_t, row_t = self.pixel(*_TARGET[:2])
        left = -(col_t - 0.5) / self.col_scale
        right = left + WIDTH / self.col_scale
        top = (row_t + 0.5) / plane_row_scale
        bottom = top - HEIGHT / plane_row_scale
        near, far = _DISTANCE - 2.0, _DISTANCE + 2.0
        s = near / _DISTANCE
        return p.computeProjectionMatrix(left * s, right * s, bottom * s, top * s, near, far)


FRONT = Camera("front", 251.0, 3.0, 178.0, 34.0, math.radians(45))
TOP = Camera("top", 251.0, 2.0, 252.0, 1.0, math.radians(90) - 1e-9)
CAMERAS = {"front": FRONT, "top": TOP}
