"""The tabletop world: one PyBullet DIRECT client holding VIMA's workspace, its objects and its two cameras.

A world is made once per process and `reset` for every episode; reset clears the simulation completely, so an
episode's physics never depends on the episodes run before it (same seed, same bytes, whatever the worker).
Shape files and textures are generated once and cached on disk (see shapes.py and textures.py); renders of lone
objects for "object" prompt assets are cached in memory, since the same object looks the same in every episode.
"""
from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
import pybullet as p
from pybullet_utils.bullet_client import BulletClient

from vimagen.quiet import silenced
from vimagen.records import ObjectInfo, Observation, Pose, yaw_quaternion
from vimagen.sim import shapes, textures
from vimagen.sim.cameras import CAMERAS, HEIGHT, WIDTH, Camera

# VIMA's workspace (robot frame, metres).
X_BOUNDS = (0.25, 0.75)
Y_BOUNDS = (-0.5, 0.5)
WORKSPACE_CENTRE = (0.5, 0.0)
TIME_STEP = 1.0 / 240.0
PLANE_ID, TABLE_ID = 0, 1  # body ids after reset, also their segmentation values
VIEWS = ("front", "top")  # what an observation holds: both cameras' RGB and segmentation
NO_OBJECT = 255  # segmentation value of pixels showing nothing (object assets' background)
# VIMA loads its UR5 (id 2) and the end effector's bodies (suction base and head, or the spatula) before the task's
# objects, so those start at id 5 (suction) or 4 (spatula). We hold the same ids with empty bodies: no collision,
# no visual, so they cost nothing and show nowhere, but every object id (and segmentation value) is VIMA's.
ROBOT_BODIES = {"suction": 3, "spatula": 2}
FIRST_OBJECT_ID = {ee: TABLE_ID + 1 + n for ee, n in ROBOT_BODIES.items()}

ASSET_YAW = math.pi / 2  # object prompt assets show the object turned this far from its yaw-0 pose
# VIMA's bowl mesh lies 4.4 cm off its origin along both axes, so its prompt pictures show it there (front centroid
# column 117, row 67). Only the pictures move: in scenes our bowl stays centred, so what is placed on it lands inside.
ASSET_OFFSET = {"bowl": (-0.044, -0.044)}

_TABLE_RGBA = (0.2, 0.2, 0.2, 1.0)
_HIDDEN_TABLE_RGBA = _TABLE_RGBA[:3] + (0.0,)  # TinyRenderer skips a shape whose alpha is 0
STUDIO_RESET_EVERY = 256  # lone-object renders between two resets of the studio client (see World._clear_studio)
# VIMA's plane has only a collision box, which TinyRenderer draws in its default white: the floor beyond the table
# shows light grey (239 under the default light, every pixel alike: it is flat and evenly lit) with segmentation id
# 0. Rasterizing a floor that covers a third of the front image costs about half a frame more, so ours is invisible
# and the pixels that show nothing are painted as VIMA's floor looks (byte for byte the same image).
FLOOR_RGB = (239, 239, 239)
_FLOOR_RGBA = np.array([FLOOR_RGB + (255,)], np.uint8).view(np.uint32)[0]  # one packed pixel (see _camera_image)
# The table is drawn the same way: rasterizing it is four fifths of a frame's cost (it covers the top image and
# half the front one, and TinyRenderer fills its hidden bottom face too), yet it never moves and no shadows fall
# on it. So it is rendered once per camera (the backdrop, with its depth) and the scene without it: an object's
# pixel stands where the object is nearer than the table, the backdrop everywhere else. The z-buffer decides on
# raw depths that the returned depth buffer rounds, and that conversion is not monotonic: over every float depth
# of the table's pixels in either camera (enumerated with its float arithmetic) a nearer fragment can come back
# at most 1 float step farther, and equal values hide either order. So where an object's depth comes within
# TABLE_TIE_ULPS steps of the table's (the foot of an object on the table) the frame is rendered again with the
# table shown, and every frame is byte for byte the frame with the table rasterized (tests/test_backdrop.py).
TABLE_TIE_ULPS = 1
# Lighting: VIMA passes no light arguments, so TinyRenderer's defaults light its images. We pass none either, and
# never may: a client keeps the last light arguments any call gave it.


@dataclass
class _Body:
    info: ObjectInfo
    scale: tuple[float, float, float]
    mass: float


class World:
    """PyBullet scene of one episode. Every object is registered with its ObjectInfo."""

    def __init__(self, asset_cache_size: int = 4096):
        self.bc = _connect()
        self._studio: BulletClient | None = None  # second client for lone-object renders
        self._studio_body: int | None = None  # the lone object it shows now
        self._studio_textures: dict[str, int] = {}
        self._studio_shapes = 0  # visual shapes made since its last reset
        self._asset_cache: OrderedDict = OrderedDict()
        self._asset_cache_size = asset_cache_size
        self.bodies: dict[int, _Body] = {}
        self._textures: dict[str, int] = {}
        self.views: tuple[str, ...] = VIEWS  # the cameras `observe` renders (evaluation may record the front alone)
        self.reset()

    # ---------------------------------------------------------------- scene
    def reset(self, end_effector: str = "suction") -> None:
        """Empty the scene: plane, table and the robot's (empty) bodies, so objects get VIMA's ids from
        ``FIRST_OBJECT_ID[end_effector]`` on."""
        if end_effector not in ROBOT_BODIES:
            raise ValueError(f"unknown end effector {end_effector!r}; expected one of {tuple(ROBOT_BODIES)}")
        bc = self.bc
        bc.resetSimulation()
        bc.setGravity(0, 0, -9.8)
        bc.setTimeStep(TIME_STEP)
        bc.setPhysicsEngineParameter(numSolverIterations=20, deterministicOverlappingPairs=1)
        self.bodies.clear()
        self._textures.clear()
        _add_floor_and_table(bc, table_shown=False)  # the table is drawn from its backdrop (see TABLE_TIE_ULPS)
        for _ in range(ROBOT_BODIES[end_effector]):
            bc.createMultiBody(0, -1, -1, (0, 0, 0))
        self.end_effector = end_effector

    def _texture(self, name: str) -> int:
        return _texture_id(self.bc, self._textures, name)

    def add_object(self, shape: str, texture: str, position: tuple[float, float] | tuple[float, float, float],
                   yaw: float = 0.0, scale: float | tuple[float, float, float] = 1.0, role: str = "dragged",
                   fixed: bool | None = None) -> ObjectInfo:
        """Spawn `shape` with `texture`. A 2D position rests the object on the table (z = half its height).

        `scale` multiplies the shape's nominal size per axis. Bases and sweep parts are fixed unless told.
        """
        scale3 = tuple(float(k) for k in ((scale,) * 3 if np.isscalar(scale) else scale))
        asset, mesh_scale = shapes.sized_asset(shape, scale3)
        size = tuple(float(s * k) for s, k in zip(asset.spec.size, mesh_scale))
        if len(position) == 2:
            position = (position[0], position[1], size[2] / 2)
        if fixed is None:
            fixed = asset.spec.mass == 0.0
        mass = 0.0 if fixed else (asset.spec.mass or 0.1)
        bc = self.bc
        col = bc.createCollisionShape(p.GEOM_MESH, fileName=str(asset.collision_path), meshScale=mesh_scale)
        vis = bc.createVisualShape(p.GEOM_MESH, fileName=str(asset.visual_path), meshScale=mesh_scale)
        body = bc.createMultiBody(mass, col, vis, position, yaw_quaternion(yaw))
        bc.changeVisualShape(body, -1, rgbaColor=(1, 1, 1, 1), textureUniqueId=self._texture(texture))
        bc.changeDynamics(body, -1, lateralFriction=0.6, spinningFriction=0.002, rollingFriction=0.0001,
                          restitution=0.0, linearDamping=0.04, angularDamping=0.04)
        info = ObjectInfo(body, shape, texture, size, role, self.pose(body))
        self.bodies[body] = _Body(info, scale3, mass)
        return info

    def remove_object(self, obj_id: int) -> None:
        """Take an object out again (objects that appear only in a prompt picture)."""
        self.bc.removeBody(obj_id)
        del self.bodies[obj_id]

    @property
    def objects(self) -> list[ObjectInfo]:
        return [b.info for b in self.bodies.values()]

    def info(self, obj_id: int) -> ObjectInfo:
        return self.bodies[obj_id].info

    def is_movable(self, obj_id: int) -> bool:
        return obj_id in self.bodies and self.bodies[obj_id].mass > 0

    def pose(self, obj_id: int) -> Pose:
        pos, orn = self.bc.getBasePositionAndOrientation(obj_id)
        return Pose(tuple(pos), tuple(orn))

    def set_pose(self, obj_id: int, position, yaw: float | None = None, rotation=None) -> None:
        if rotation is None:
            rotation = yaw_quaternion(yaw) if yaw is not None else self.pose(obj_id).rotation
        if len(position) == 2:
            position = (position[0], position[1], self.info(obj_id).size[2] / 2)
        self.bc.resetBasePositionAndOrientation(obj_id, position, rotation)
        self.bc.resetBaseVelocity(obj_id, (0, 0, 0), (0, 0, 0))

    def xy(self, obj_id: int) -> np.ndarray:
        return np.asarray(self.pose(obj_id).position[:2])

    def in_workspace(self, obj_id: int) -> bool:
        x, y, z = self.pose(obj_id).position
        return X_BOUNDS[0] <= x <= X_BOUNDS[1] and Y_BOUNDS[0] <= y <= Y_BOUNDS[1] and z > -0.05

    def finalize_objects(self) -> list[ObjectInfo]:
        """Object infos with their final poses (pose_after)."""
        for obj_id, body in self.bodies.items():
            body.info.pose_after = self.pose(obj_id)
        return self.objects

    # -------------------------------------------------------------- sampling
    def footprint(self, obj_id: int) -> np.ndarray:
        """Corners (4, 2) of the object's footprint rectangle at its current pose."""
        info = self.info(obj_id)
        return _rectangle(self.xy(obj_id), info.size[:2], self.pose(obj_id).yaw)

    def sample_free_pose(self, rng: np.random.Generator, size: tuple[float, float, float],
                         yaw: float | None = None, margin: float = 0.01, bounds: tuple | None = None,
                         tries: int = 300, edge: float = 0.0) -> tuple[float, float, float] | None:
        """A uniformly random (x, y, yaw) where a footprint of `size` lies inside the workspace (or `bounds`)
        without overlapping any existing object's footprint (rectangles, `margin` apart), its centre at least
        `edge` from the workspace's sides (see `edge_room`). None if none found. The yaw is drawn uniformly unless
        given."""
        (x0, x1), (y0, y1) = bounds or (X_BOUNDS, Y_BOUNDS)
        cx = (max(x0, X_BOUNDS[0] + edge), min(x1, X_BOUNDS[1] - edge))
        cy = (max(y0, Y_BOUNDS[0] + edge), min(y1, Y_BOUNDS[1] - edge))
        if cx[0] >= cx[1] or cy[0] >= cy[1]:
            return None
        others = [self.footprint(i) for i in self.bodies]
        grown = (size[0] + margin, size[1] + margin)
        for _ in range(tries):
            theta = float(rng.uniform(-math.pi, math.pi)) if yaw is None else yaw
            xy = (float(rng.uniform(*cx)), float(rng.uniform(*cy)))
            rect = _rectangle(xy, size[:2], theta)
            if rect[:, 0].min() < x0 or rect[:, 0].max() > x1 or rect[:, 1].min() < y0 or rect[:, 1].max() > y1:
                continue
            test = _rectangle(xy, grown, theta)
            if not any(_overlap(test, o) for o in others):
                return xy[0], xy[1], theta
        return None

    # ------------------------------------------------------------- physics
    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.bc.stepSimulation()

    def settle(self, max_steps: int = 480, check_every: int = 12, lin_tol: float = 5e-3,
               ang_tol: float = 5e-2) -> int:
        """Simulate until every movable object is still (or `max_steps`); returns the steps taken."""
        movable = [i for i, b in self.bodies.items() if b.mass > 0]
        steps = 0
        while steps < max_steps:
            self.step(check_every)
            steps += check_every
            still = True
            for i in movable:
                lin, ang = self.bc.getBaseVelocity(i)
                if max(map(abs, lin)) > lin_tol or max(map(abs, ang)) > ang_tol:
                    still = False
                    break
            if still:
                break
        return steps

    def surface_height(self, xy_points: np.ndarray, ignore: int | None = None) -> float:
        """Highest surface z under any of the given (x, y) points (table top is 0)."""
        starts = [(x, y, 1.0) for x, y in xy_points]
        ends = [(x, y, -0.05) for x, y in xy_points]
        best = 0.0
        for hit in self.bc.rayTestBatch(starts, ends):
            body, z = hit[0], hit[3][2]
            if body >= 0 and body != ignore:
                best = max(best, z)
        return best

    def top_body_at(self, x: float, y: float) -> tuple[int, float]:
        """The body first hit by a ray straight down at (x, y), and the hit height."""
        hit = self.bc.rayTest((x, y, 1.0), (x, y, -0.05))[0]
        return hit[0], hit[3][2]

    # ------------------------------------------------------------ rendering
    def render(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """RGB and segmentation of the scene: the objects rendered without the table, over the table's backdrop
        (see TABLE_TIE_ULPS); where the two come too close to tell, the frame rendered with the table shown."""
        rgba, depth, seg = _camera_image(self.bc, camera)
        back = _backdrop(camera)
        shown = seg >= 0
        over = shown & back.table
        objects, table = depth[over], back.depth[over]
        if (np.abs(objects - table) <= TABLE_TIE_ULPS * back.spacing[over]).any():
            self.bc.changeVisualShape(TABLE_ID, -1, rgbaColor=_TABLE_RGBA)
            try:
                rgba, _, seg = _camera_image(self.bc, camera)
            finally:
                self.bc.changeVisualShape(TABLE_ID, -1, rgbaColor=_HIDDEN_TABLE_RGBA)
            return _rgb_segm(*_floor(rgba, seg))
        shown[over] = objects < table
        return _rgb_segm(np.where(shown, rgba, back.rgba), np.where(shown, _segm(seg), back.segm))

    def observe(self) -> Observation:
        """The table seen by the cameras in `views`; a view left out is None in the observation."""
        rgb_f, seg_f = self.render(CAMERAS["front"]) if "front" in self.views else (None, None)
        rgb_t, seg_t = self.render(CAMERAS["top"]) if "top" in self.views else (None, None)
        return Observation(rgb_f, rgb_t, seg_f, seg_t)

    def render_object_asset(self, info: ObjectInfo, display_scale: float = 1.0, texture: str | None = None,
                            scale: tuple[float, float, float] | None = None) -> Observation:
        """The object alone on white, seen by both cameras, as VIMA draws it: at the workspace centre, turned +90
        degrees from its yaw-0 pose, its mesh origin at the table's height (VIMA loads it at z = 0: kit shapes have
        their origin on their bottom face, boxes and bases at their centre).

        `display_scale` enlarges it in the picture (tiny objects such as the sweeps' small blocks); `texture` and
        `scale` show it in another texture (e.g. the neutral grey) or size than its own."""
        if scale is None:
            scale = self.bodies[info.obj_id].scale if info.obj_id in self.bodies else \
                tuple(s / n for s, n in zip(info.size, shapes.SHAPES[info.shape].size))
        key = (info.shape, texture or info.texture, tuple(float(k * display_scale) for k in scale))
        cached = self._asset_cache.get(key)
        if cached is None:
            cached = self._asset_cache[key] = {}
            if len(self._asset_cache) > self._asset_cache_size:
                self._asset_cache.popitem(last=False)
        else:
            self._asset_cache.move_to_end(key)
        missing = [v for v in self.views if v not in cached]
        if missing:  # only the views asked for are rendered (an evaluation's record may want the front alone)
            cached.update(zip(missing, self._render_lone(*key, missing)))
        (rgb_f, segm_f), (rgb_t, segm_t) = (cached[v].expand(info.obj_id) if v in self.views else (None, None)
                                            for v in VIEWS)
        return Observation(rgb_f, rgb_t, segm_f, segm_t)

    def _render_lone(self, shape: str, texture: str, scale3: tuple[float, float, float], views: list[str]):
        st = self._clear_studio()
        asset, mesh_scale = shapes.sized_asset(shape, scale3)
        vis = st.createVisualShape(p.GEOM_MESH, fileName=str(asset.visual_path), meshScale=mesh_scale)
        z = asset.spec.size[2] * mesh_scale[2] / 2 if asset.spec.category == "dragged" else 0.0
        dx, dy = ASSET_OFFSET.get(shape, (0.0, 0.0))
        body = st.createMultiBody(0, -1, vis, (WORKSPACE_CENTRE[0] + dx, WORKSPACE_CENTRE[1] + dy, z),
                                  yaw_quaternion(ASSET_YAW))
        st.changeVisualShape(body, -1, rgbaColor=(1, 1, 1, 1),
                             textureUniqueId=_texture_id(st, self._studio_textures, texture))
        self._studio_body = body
        return [_LoneView.crop(*_render(st, CAMERAS[view]), body) for view in views]

    def _clear_studio(self) -> BulletClient:
        """The studio with nothing in it. It only renders (no physics), and one lone object draws the same whatever
        was drawn before, so the last object is taken out and the decoded textures kept: resetting it and decoding
        the texture again cost about as much as the render. Every STUDIO_RESET_EVERY objects it is reset after all,
        as PyBullet keeps every visual shape made until then."""
        if self._studio is None:
            self._studio = _connect()
        st = self._studio
        if self._studio_shapes >= STUDIO_RESET_EVERY:
            st.resetSimulation()
            self._studio_textures.clear()
            self._studio_body, self._studio_shapes = None, 0
        if self._studio_body is not None:
            st.removeBody(self._studio_body)
            self._studio_body = None
        self._studio_shapes += 1
        return st

    def close(self) -> None:
        for client in (self.bc, self._studio):
            if client is not None:
                client.disconnect()


class _Client(BulletClient):
    """A BulletClient whose finaliser tolerates a construction cut short: a SIGTERM during `connect` leaves it
    without `_client`, and the library's own __del__ then prints "Exception ignored in BulletClient.__del__" and a
    traceback on stderr as the process exits (a stopped run must say one line).

    It also keeps each PyBullet function it hands out, bound to its client: the library's __getattr__ builds a new
    partial (after an `inspect` check) on every call, about 20000 times an evaluation benchmark."""

    def __getattr__(self, name: str):
        attribute = super().__getattr__(name)
        if name != "disconnect" and isinstance(attribute, functools.partial):  # disconnect also marks it closed
            self.__dict__[name] = attribute
        return attribute

    def __del__(self):
        if "_client" in self.__dict__:
            super().__del__()


def _texture_id(bc: BulletClient, loaded: dict[str, int], name: str) -> int:
    """The id of texture `name` in client `bc`, loaded on first use; `loaded` holds the client's ids until its
    next resetSimulation, which frees them."""
    if name not in loaded:
        loaded[name] = bc.loadTexture(str(textures.texture_path(name)))
    return loaded[name]


def _connect() -> BulletClient:
    """A DIRECT client, without the banner PyBullet's C code prints to stdout on connecting."""
    with silenced(1):
        return _Client(connection_mode=p.DIRECT)


def _add_floor_and_table(bc: BulletClient, table_shown: bool) -> None:
    """VIMA's plane (a collision box, never drawn: see FLOOR_RGB) and table, as bodies PLANE_ID and TABLE_ID."""
    plane = bc.createMultiBody(
        0, bc.createCollisionShape(p.GEOM_BOX, halfExtents=(3, 3, 0.01)),
        bc.createVisualShape(p.GEOM_BOX, halfExtents=(3, 3, 0.01), rgbaColor=(1, 1, 1, 0)), (0, 0, -0.0115))
    half = ((X_BOUNDS[1] - X_BOUNDS[0]) / 2, (Y_BOUNDS[1] - Y_BOUNDS[0]) / 2, 0.0005)
    table = bc.createMultiBody(
        0, bc.createCollisionShape(p.GEOM_BOX, halfExtents=half),
        bc.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_TABLE_RGBA if table_shown else
                             _HIDDEN_TABLE_RGBA),
        (WORKSPACE_CENTRE[0], WORKSPACE_CENTRE[1], -0.0005))
    assert (plane, table) == (PLANE_ID, TABLE_ID)
    for body in (plane, table):
        bc.changeDynamics(body, -1, lateralFriction=0.6, restitution=0.0)


@dataclass(frozen=True)
class _Backdrop:
    """What one camera sees of the empty world: the frame (RGBA packed in uint32, floor painted), its segmentation,
    the depth, where the table shows, and the float step of each pixel's depth (for the tie test of World.render)."""

    rgba: np.ndarray
    segm: np.ndarray
    depth: np.ndarray
    table: np.ndarray
    spacing: np.ndarray


@functools.cache
def _backdrop(camera: Camera) -> _Backdrop:
    bc = _connect()
    try:
        _add_floor_and_table(bc, table_shown=True)
        rgba, depth, seg = _camera_image(bc, camera)
    finally:
        bc.disconnect()
    rgba, segm = _floor(rgba, seg)
    for array in (rgba, segm, depth):
        array.flags.writeable = False
    return _Backdrop(rgba, segm, depth, segm == TABLE_ID, np.spacing(depth))


def _camera_image(bc: BulletClient, camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One TinyRenderer frame: RGBA packed in uint32 (one value per pixel, so that masks select whole pixels at
    numpy's speed), depth buffer and raw segmentation (-1 where nothing shows)."""
    _, _, rgba, depth, seg = bc.getCameraImage(WIDTH, HEIGHT, camera.view_matrix, camera.projection_matrix,
                                               renderer=p.ER_TINY_RENDERER)
    rgba = np.ascontiguousarray(rgba, dtype=np.uint8).reshape(HEIGHT, WIDTH, 4).view(np.uint32)[:, :, 0]
    return rgba, np.asarray(depth, np.float32).reshape(HEIGHT, WIDTH), np.asarray(seg, np.int32).reshape(HEIGHT, WIDTH)


def _segm(seg: np.ndarray, empty: int | None = None) -> np.ndarray:
    """uint8 segmentation of raw values: the object ids (lower 24 bits), `empty` where nothing shows if given."""
    ids = seg & ((1 << 24) - 1)
    return (ids if empty is None else np.where(seg < 0, empty, ids)).astype(np.uint8)


def _floor(rgba: np.ndarray, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Packed RGBA and uint8 segmentation where pixels that show nothing show VIMA's floor (grey, id 0)."""
    return np.where(seg < 0, _FLOOR_RGBA, rgba), _segm(seg, PLANE_ID)


def _rgb_segm(rgba: np.ndarray, segm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The (H, W, 3) uint8 RGB frame of packed RGBA pixels, beside its segmentation."""
    return np.ascontiguousarray(rgba[:, :, None].view(np.uint8)[:, :, :3]), segm


def _render(bc: BulletClient, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """RGB and uint8 segmentation of a lone-object render: pixels that show nothing are white, id NO_OBJECT."""
    rgba, _, seg = _camera_image(bc, camera)
    return _rgb_segm(rgba, _segm(seg, NO_OBJECT))


@dataclass(frozen=True)
class _LoneView:
    """A lone-object render kept small: only the object's bounding box of pixels (the rest is white)."""

    top: int
    left: int
    rgb: np.ndarray
    mask: np.ndarray

    @classmethod
    def crop(cls, rgb: np.ndarray, segm: np.ndarray, body: int) -> _LoneView:
        mask = segm == body
        rows, cols = np.nonzero(mask)
        if len(rows) == 0:
            return cls(0, 0, np.zeros((0, 0, 3), np.uint8), np.zeros((0, 0), bool))
        r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
        return cls(int(r0), int(c0), rgb[r0:r1, c0:c1].copy(), mask[r0:r1, c0:c1].copy())

    def expand(self, obj_id: int) -> tuple[np.ndarray, np.ndarray]:
        rgb = np.full((HEIGHT, WIDTH, 3), 255, np.uint8)
        segm = np.full((HEIGHT, WIDTH), NO_OBJECT, np.uint8)
        h, w = self.mask.shape
        window = (slice(self.top, self.top + h), slice(self.left, self.left + w))
        rgb[window][self.mask] = self.rgb[self.mask]
        segm[window][self.mask] = obj_id
        return rgb, segm


def _rectangle(centre, size, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = size[0] / 2, size[1] / 2
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return np.asarray(centre) + local @ np.array([[c, s], [-s, c]])


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two convex polygons overlap (separating axis test)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for ex, ey in edges:
            axis = np.array([-ey, ex])
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True
