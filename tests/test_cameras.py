"""The cameras render as VIMA's (the table where VIMA's images show it) and follow the published pixel mapping
within 1.5 pixels, as VIMA's own images do."""
import numpy as np
import pybullet as p
import pytest

from vimagen.sim.cameras import FRONT, HEIGHT, TOP, WIDTH

PUBLISHED = {
    "front": lambda x, y: ((y + 0.5) * 251 + 3, (x - 0.25) * 178 + 34),
    "top": lambda x, y: ((y + 0.5) * 251 + 2, (x - 0.25) * 252 + 1),
}
POINTS = [(0.3, -0.4), (0.5, 0.0), (0.7, 0.4), (0.6, -0.2), (0.27, -0.47), (0.73, 0.47), (0.45, 0.3)]


@pytest.mark.parametrize("camera", [FRONT, TOP], ids=lambda c: c.name)
def test_pixel_mapping_matches_published(camera):
    cid = p.connect(p.DIRECT)
    try:
        half = 0.006
        ids = [p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_BOX, halfExtents=[half, half, 0.0005],
                                                            physicsClientId=cid),
                                 [x, y, 0.0005], physicsClientId=cid) for x, y in POINTS]
        seg = np.asarray(p.getCameraImage(WIDTH, HEIGHT, camera.view_matrix, camera.projection_matrix,
                                          renderer=p.ER_TINY_RENDERER, physicsClientId=cid)[4]).reshape(HEIGHT,
                                                                                                     WIDTH)
        for body, (x, y) in zip(ids, POINTS):
            rows, cols = np.nonzero(seg == body)
            col, row = (cols.min() + cols.max() + 1) / 2, (rows.min() + rows.max() + 1) / 2
            want_col, want_row = PUBLISHED[camera.name](x, y)
            assert abs(col - want_col) <= 1.5 and abs(row - want_row) <= 1.5, (camera.name, x, y, col, row)
            assert camera.pixel(x, y) == pytest.approx((want_col, want_row))
            assert camera.table_point(*camera.pixel(x, y)) == pytest.approx((x, y))
    finally:
        p.disconnect(cid)


# Where VIMA-Bench's images show the table (rows, columns; vimabench-measured.json, "scene")
VIMA_TABLE = {"front": ((35, 123), (3, 253)), "top": ((1, 125), (3, 253))}


@pytest.mark.parametrize("camera", [FRONT, TOP], ids=lambda c: c.name)
def test_table_lies_where_vimas_images_show_it(camera):
    cid = p.connect(p.DIRECT)
    try:
        table = p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_BOX, halfExtents=[0.25, 0.5, 0.0005],
                                                             physicsClientId=cid), [0.5, 0, -0.0005],
                                  physicsClientId=cid)
        seg = np.asarray(p.getCameraImage(WIDTH, HEIGHT, camera.view_matrix, camera.projection_matrix,
                                          renderer=p.ER_TINY_RENDERER, physicsClientId=cid)[4]).reshape(HEIGHT, WIDTH)
        rows, cols = np.nonzero(seg == table)
        assert ((rows.min(), rows.max()), (cols.min(), cols.max())) == VIMA_TABLE[camera.name]
    finally:
        p.disconnect(cid)
