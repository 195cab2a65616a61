"""End effectors: suction pick-and-place and spatula push, simulated with physics.

VIMA hides the arm in every image, so no arm is simulated: a suction cup grasps the top-most object under pose0
(nothing if that is the table or a fixed base), carries it through the air (it follows the gripper rigidly, turning
by the action's yaw about the suction point), lowers it until it is just above whatever lies under its footprint at
pose1 and lets go; gravity does the rest, so objects topple, stack and fall into receptacles by themselves.
The spatula is a dynamic blade dragged by a stiff constraint along the table from pose0 to pose1; what it meets is
pushed, and pushed objects push each other.
"""
from __future__ import annotations

import math

import numpy as np
import pybullet as p

from vimagen.records import Action, yaw_quaternion
from vimagen.sim.world import PLANE_ID, TABLE_ID, TIME_STEP, World

SUCTION, SPATULA = "suction", "spatula"
END_EFFECTORS = (SUCTION, SPATULA)
_RELEASE_GAP = 0.004  # metres between the held object's bottom and the surface when it is let go
SPATULA_HALF_EXTENTS = (0.004, 0.03, 0.015)  # blade: thin along the push, 6 cm wide
SPATULA_SPEED = 0.25  # m/s, slow enough that pushed blocks stop within a few mm of the blade
# The blade starts this far behind pose0 and stops as far behind pose1, so that a block centred at pose0 ends
# centred near pose1 (half a small block, the blade's half thickness and a small gap).
SPATULA_BACKOFF = 0.015 + SPATULA_HALF_EXTENTS[0] + 0.004


def execute(world: World, action: Action, end_effector: str) -> int:
    """Carry out one action; returns the id of the object grasped (suction) or -1."""
    if end_effector == SUCTION:
        return pick_place(world, action)
    if end_effector == SPATULA:
        push(world, action)
        return -1
    raise ValueError(f"unknown end effector {end_effector!r}; expected one of {END_EFFECTORS}")


def pick_place(world: World, action: Action) -> int:
    x0, y0 = action.pose0_position
    obj, _ = world.top_body_at(x0, y0)
    if not world.is_movable(obj):
        world.settle(max_steps=24)
        return -1
    pose = world.pose(obj)
    dyaw = action.delta_yaw
    c, s = math.cos(dyaw), math.sin(dyaw)
    offset = np.asarray(pose.position[:2]) - (x0, y0)
    centre = np.asarray(action.pose1_position) + (c * offset[0] - s * offset[1], s * offset[0] + c * offset[1])
    _, rotation = p.multiplyTransforms((0, 0, 0), yaw_quaternion(dyaw), (0, 0, 0), pose.rotation)
    # Hold it high above the table to measure its footprint at the place pose, then lower it onto what is there.
    world.set_pose(obj, (centre[0], centre[1], 1.0), rotation=rotation)
    lo, hi = world.bc.getAABB(obj)
    gx = np.linspace(lo[0] + 0.002, hi[0] - 0.002, 5)
    gy = np.linspace(lo[1] + 0.002, hi[1] - 0.002, 5)
    grid = np.stack(np.meshgrid(gx, gy), -1).reshape(-1, 2)
    surface = world.surface_height(grid, ignore=obj)
    z = surface + (1.0 - lo[2]) + _RELEASE_GAP
    world.set_pose(obj, (centre[0], centre[1], z), rotation=rotation)
    world.settle()
    return obj


def push(world: World, action: Action) -> None:
    bc = world.bc
    start = np.asarray(action.pose0_position, dtype=float)
    end = np.asarray(action.pose1_position, dtype=float)
    delta = end - start
    length = float(np.linalg.norm(delta))
    yaw = math.atan2(delta[1], delta[0]) if length > 1e-6 else 0.0
    back = np.array([math.cos(yaw), math.sin(yaw)]) * SPATULA_BACKOFF
    start, end = start - back, end - back
    rotation = yaw_quaternion(yaw)
    z = SPATULA_HALF_EXTENTS[2] + 0.002
    blade = bc.createMultiBody(
        1.0, bc.createCollisionShape(p.GEOM_BOX, halfExtents=SPATULA_HALF_EXTENTS), -1,
        (start[0], start[1], z), rotation)
    for other in (PLANE_ID, TABLE_ID):
        bc.setCollisionFilterPair(blade, other, -1, -1, 0)
    bc.changeDynamics(blade, -1, lateralFriction=0.3)
    drive = bc.createConstraint(blade, -1, -1, -1, p.JOINT_FIXED, (0, 0, 0), (0, 0, 0),
                                (start[0], start[1], z), childFrameOrientation=rotation)
    n = max(1, int(math.ceil(length / (SPATULA_SPEED * TIME_STEP))))
    for k in range(1, n + 1):
        target = start + delta * (k / n)
        bc.changeConstraint(drive, (target[0], target[1], z), rotation, maxForce=300)
        bc.stepSimulation()
    world.step(12)  # let the blade stop at its end point before it is lifted away
    bc.removeConstraint(drive)
    bc.removeBody(blade)
    world.settle()

