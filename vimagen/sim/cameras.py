"""VIMA's two 256x128 cameras, and the published pixel mapping that LLaRA reads their images with.

Each camera is rendered as VIMA-Bench renders it: a near-orthographic camera 1000 m away (position, orientation,
focal length and depth range as VIMA's), so every object lands on the same pixels, down to the sub-pixel phase
that decides how many pixels a thin border covers. LLaRA converts between table points and pixels with a
published affine mapping, which these cameras follow within 1.5 pixels (as VIMA's own images do; tests check it):

    front: column = (y + 0.5) * 251 + 3, row = (x - 0.25) * 178 + 34   (45 degrees, from the +x side)
    top:   column = (y + 0.5) * 251 + 2, row = (x - 0.25) * 252 + 1    (straight down)

`Camera.pixel` and `Camera.table_point` are that mapping: what converters use for coordinates in text.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pybullet as p

WIDTH, HEIGHT = 256, 128


@dataclass(frozen=True)
class Camera:
    """A camera: its pose and lens (VIMA's), and the published affine map from table (x, y) to pixels."""

    name: str
    col_scale: float  # pixels per metre of y
    col_offset: float  # column of y = -0.5
    row_scale: float  # pixels per metre of x (on the table plane)
    row_offset: float  # row of x = 0.25
    position: tuple[float, float, float]  # metres
    euler: tuple[float, float, float]  # radians; the camera looks along R (0, 0, 1) with R (0, -1, 0) up
    focal: float  # pixels
    depth_range: tuple[float, float]  # metres

    def pixel(self, x: float, y: float) -> tuple[float, float]:
        """Continuous (column, row) of the table point (x, y); the pixel is their floor."""
        return (y + 0.5) * self.col_scale + self.col_offset, (x - 0.25) * self.row_scale + self.row_offset

    def table_point(self, col: float, row: float) -> tuple[float, float]:
        """Inverse of `pixel` for points on the table (z = 0)."""
        return (row - self.row_offset) / self.row_scale + 0.25, (col - self.col_offset) / self.col_scale - 0.5

    @cached_property
    def view_matrix(self) -> tuple:
        rot = np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(self.euler))).reshape(3, 3)
        look, up = rot @ np.array([0.0, 0.0, 1.0]), rot @ np.array([0.0, -1.0, 0.0])
        return p.computeViewMatrix(self.position, tuple(np.asarray(self.position) + look), tuple(up))

    @cached_property
    def projection_matrix(self) -> tuple:
        fov = 2 * math.degrees(math.atan(HEIGHT / 2 / self.focal))  # vertical field of view
        return p.computeProjectionMatrixFOV(fov, WIDTH / HEIGHT, *self.depth_range)


# VIMA's front camera sits 0.09 m nearer the robot than the workspace centre, so the table fills the lower image.
FRONT = Camera("front", 251.0, 3.0, 178.0, 34.0, position=(1000.41, 0.0, 1000.0),
               euler=(math.pi / 4, math.pi, -math.pi / 2), focal=640000 // 1.80, depth_range=(900.0, 10001.0))
TOP = Camera("top", 251.0, 2.0, 252.0, 1.0, position=(0.5, 0.0, 1000.0), euler=(0.0, math.pi, -math.pi / 2),
             focal=640000 // 2.55, depth_range=(900.0, 1001.0))
CAMERAS = {"front": FRONT, "top": TOP}
