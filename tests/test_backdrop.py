"""The world draws the table from a backdrop rendered once per camera (world.TABLE_TIE_ULPS): every frame must be
byte for byte the frame TinyRenderer gives with the table rasterized, also for objects sunk into the table, lying
on the floor beside it and cut by its edge, and whether the frame was composited or rendered again for a tie."""
import numpy as np
import pytest

from vimagen.sim import effectors
from vimagen.sim import world as world_module
from vimagen.sim.cameras import CAMERAS
from vimagen.sim.episode import make_task
from vimagen.sim.world import TABLE_ID, World


def rasterized(world: World, camera):
    """The frame with the table shown, as the world rendered it before the backdrop."""
    world.bc.changeVisualShape(TABLE_ID, -1, rgbaColor=world_module._TABLE_RGBA)
    try:
        rgba, _, seg = world_module._camera_image(world.bc, camera)
    finally:
        world.bc.changeVisualShape(TABLE_ID, -1, rgbaColor=world_module._HIDDEN_TABLE_RGBA)
    return world_module._rgb_segm(*world_module._floor(rgba, seg))


def check_views(world, counts):
    for camera in CAMERAS.values():
        rgb, segm = world.render(camera)
        want_rgb, want_segm = rasterized(world, camera)
        np.testing.assert_array_equal(segm, want_segm)
        np.testing.assert_array_equal(rgb, want_rgb)
        counts[camera.name] += 1


@pytest.mark.parametrize("task", ["visual_manipulation", "rearrange", "sweep_without_exceeding", "twist"])
def test_frames_equal_the_rasterized_table(world, task):
    counts = {"front": 0, "top": 0}
    for seed in range(3):
        t = make_task(world, task, "train", seed)
        t.reset()
        world.settle()
        check_views(world, counts)
        for _ in range(2):
            effectors.execute(world, t.oracle(), t.end_effector)
            check_views(world, counts)
            if t.evaluate().done:
                break
    assert counts["front"] >= 6


def test_objects_below_beside_and_across_the_table(world):
    world.reset()
    placed = [("block", (0.5, 0.0, 0.004)),  # sunk 6 mm into the table: its foot hidden by the table top
              ("block", (0.8, 0.2, -0.0015)),  # on the floor, beyond the table's near edge
              ("block", (0.75, -0.2, 0.01)),  # across the near edge
              ("block", (0.5, 0.55, -0.0015)),  # on the floor beside it
              ("bowl", (0.3, -0.3))]
    counts = {"front": 0, "top": 0}
    for shape, position in placed:
        world.add_object(shape, "red", position, yaw=0.3, fixed=True)
        check_views(world, counts)


def test_ties_are_rendered_again(world, monkeypatch):
    """Objects resting on the table put some pixels of their foot within the tie band: those frames come from a
    second render with the table shown, the others from the backdrop (both paths are taken, both exact)."""
    calls = []
    real = world_module._camera_image
    monkeypatch.setattr(world_module, "_camera_image", lambda bc, camera: calls.append(camera.name) or real(bc, camera))
    renders = again = 0
    for seed in range(6):
        t = make_task(world, "visual_manipulation", "train", seed)
        t.reset()
        world.settle()
        calls.clear()
        world.render(CAMERAS["front"])
        renders += 1
        again += len(calls) - 1
    assert 0 < again < renders


def _returned_depth(camera, zbuffer: np.ndarray) -> np.ndarray:
    """The depth PyBullet's TinyRenderer returns for raw z-buffer values, with its float arithmetic: float32
    products and sums, the denominator's constant term in double (its `2.` literal)."""
    proj = np.float32(camera.projection_matrix)
    near, far = proj[14] / (proj[10] - np.float32(1)), proj[14] / (proj[10] + np.float32(1))
    z_c = -zbuffer
    numerator = far * (near + z_c)
    denominator = 2.0 * np.float64(far) * np.float64(near) + (far * z_c).astype(np.float64) - (near * z_c)
    return (numerator.astype(np.float64) / denominator).astype(np.float32)


@pytest.mark.parametrize("name", ["front", "top"])
def test_the_tie_band_covers_the_depth_conversion(name):
    """World.render orders an object and the table by their returned depths, which the z-buffer's raw values pass
    through a rounding conversion. Enumerating every float z-buffer value around the table's: a nearer fragment
    comes back at most one float step farther, so a gap of more than TABLE_TIE_ULPS steps decides the order. The
    enumerated conversion is PyBullet's: every depth the table returns is one of its values."""
    camera = CAMERAS[name]
    back = world_module._backdrop(camera)
    table_depths = back.depth[back.table]
    assert table_depths.size > 10_000
    z = np.float32(-1.0) if name == "top" else np.float32(1.0)  # the sign of the table's raw z in this camera
    lo, hi = _raw_z_range(camera, table_depths)
    bits = np.arange(np.float32(lo).view(np.int32), np.float32(hi).view(np.int32) + 1, dtype=np.int32)
    raw = np.sort(bits.view(np.float32) * z)  # every float32 in the range, farthest first (the z-buffer keeps the max)
    depth = _returned_depth(camera, raw)
    assert np.isin(table_depths, depth).all()
    farther_min = np.minimum.accumulate(depth)[:-1]  # the least depth returned for any farther raw value
    worst = ((depth[1:] - farther_min) / np.spacing(depth[1:])).max()
    assert worst <= world_module.TABLE_TIE_ULPS


def _raw_z_range(camera, depths: np.ndarray) -> tuple[float, float]:
    """Magnitudes of the raw z-buffer values that return the table's depths (the conversion inverted), padded."""
    proj = camera.projection_matrix
    near, far = proj[14] / (proj[10] - 1), proj[14] / (proj[10] + 1)
    d = np.array([depths.min(), depths.max()], np.float64)
    z_c = (far * near - 2 * d * far * near) / (d * (far - near) - far)
    magnitudes = np.abs(z_c)
    return float(magnitudes.min() * 0.999), float(magnitudes.max() * 1.001)
