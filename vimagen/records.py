"""Typed records that cross module borders: poses, objects, actions, observations, prompt assets, episodes.

Images are numpy arrays here (rgb: uint8 HxWx3, segm: uint8 HxW holding object ids); the recorder encodes them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

IDENTITY = (0.0, 0.0, 0.0, 1.0)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """xyzw quaternion of a rotation by `yaw` radians about +z."""
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def quaternion_yaw(q) -> float:
    """z Euler angle (radians) of an xyzw quaternion, as pybullet's getEulerFromQuaternion gives it."""
    x, y, z, w = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@dataclass(frozen=True)
class Pose:
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float] = IDENTITY  # xyzw

    @property
    def yaw(self) -> float:
        return quaternion_yaw(self.rotation)

    def to_dict(self) -> dict:
        return {"position": list(self.position), "rotation": list(self.rotation)}


@dataclass
class ObjectInfo:
    """One object of the scene. `obj_id` is the PyBullet body id, which is also its segmentation value."""

    obj_id: int
    shape: str  # VIMA's obj_name, e.g. "letter V"
    texture: str  # VIMA's texture_name, e.g. "red and purple stripe"
    size: tuple[float, float, float]  # bounding box (m)
    role: str  # "dragged", "base", "distractor", "constraint", ...
    pose_before: Pose
    pose_after: Pose | None = None

    @property
    def description(self) -> str:
        return f"{self.texture} {self.shape}"


@dataclass(frozen=True)
class Action:
    """One primitive. Suction: pick at pose0, place at pose1; spatula: sweep from pose0 to pose1.

    The held object turns by yaw(pose1_rotation) - yaw(pose0_rotation) about the suction point.
    `obj_id` is the object the oracle meant to move (-1 when unknown, e.g. a policy's action).
    """

    pose0_position: tuple[float, float]
    pose1_position: tuple[float, float]
    pose0_rotation: tuple[float, float, float, float] = IDENTITY
    pose1_rotation: tuple[float, float, float, float] = IDENTITY
    obj_id: int = -1

    @classmethod
    def from_row(cls, row: dict) -> "Action":
        """The action of an episode row's "actions" list (as read from a shard)."""
        return cls(tuple(row["pose0_position"]), tuple(row["pose1_position"]), tuple(row["pose0_rotation"]),
                   tuple(row["pose1_rotation"]), row["obj_id"])

    @property
    def delta_yaw(self) -> float:
        return quaternion_yaw(self.pose1_rotation) - quaternion_yaw(self.pose0_rotation)


@dataclass
class Observation:
    """Both cameras' RGB and segmentation frames. A generated episode holds all four; an evaluation recorded with
    `--record policy` holds the front view alone, its top-view fields None."""

    rgb_front: np.ndarray | None
    rgb_top: np.ndarray | None
    segm_front: np.ndarray | None
    segm_top: np.ndarray | None


@dataclass
class PromptAsset:
    """An image placeholder of the prompt: "object" (one object alone on white) or "scene" (the table)."""

    name: str
    type: str
    image: Observation
    objects: list[ObjectInfo]


@dataclass
class Status:
    success: bool = False
    failure: str | None = None  # why the episode can no longer succeed

    @property
    def done(self) -> bool:
        return self.success or self.failure is not None


@dataclass
class Episode:
    task: str
    partition: str
    seed: int
    prompt: str
    prompt_assets: list[PromptAsset]
    observations: list[Observation]
    actions: list[Action]
    end_effector: str  # "suction" | "spatula"
    objects: list[ObjectInfo]
    success: bool
    failure: str | None = None
    task_info: dict = field(default_factory=dict)  # what the task drew: angle, order, direction, ...

    @property
    def episode_id(self) -> str:
        return episode_id(self.task, self.partition, self.seed)


def episode_id(task: str, partition: str, seed: int) -> str:
    return f"{task}-{partition}-{seed:07d}"
