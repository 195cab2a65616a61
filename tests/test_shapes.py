"""Shapes: files load in PyBullet at the right size, bodies rest flat, receptacles hold, meshes are well
formed, files are deterministic, and every shape renders (a grid of all goes to /tmp/shapes_grid.png)."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pybullet as p
import pytest

from vimagen.sim import shapes
from vimagen.sim.shapes import SHAPES, ShapeAsset, shape_asset

DRAGGED = [n for n, s in SHAPES.items() if s.category == "dragged"]
RESTING = [n for n, s in SHAPES.items() if s.category in ("dragged", "box")]
RECEPTACLES = ("bowl", "container", "pan")
GRID_PATH = Path("/tmp/shapes_grid.png")


# ----------------------------------------------------------------------------- fixtures and helpers


@pytest.fixture(scope="module")
def assets() -> dict[str, ShapeAsset]:
    """Every shape through the public API (conftest points VIMAGEN_CACHE at a per-run folder)."""
    return {name: shape_asset(name) for name in SHAPES}


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    p.setGravity(0, 0, -9.8, physicsClientId=cid)
    p.setTimeStep(1 / 240, physicsClientId=cid)
    yield cid
    p.disconnect(cid)


def spawn(cid: int, asset: ShapeAsset, position, yaw: float = 0.0, mass: float | None = None,
          scale=(1.0, 1.0, 1.0), visual: bool = False) -> int:
    col = p.createCollisionShape(p.GEOM_MESH, fileName=str(asset.collision_path), meshScale=scale,
                                 physicsClientId=cid)
    vis = -1
    if visual:
        vis = p.createVisualShape(p.GEOM_MESH, fileName=str(asset.visual_path), meshScale=scale,
                                  physicsClientId=cid)
    m = asset.spec.mass if mass is None else mass
    return p.createMultiBody(m, col, vis, position, p.getQuaternionFromEuler((0, 0, yaw)),
                             physicsClientId=cid)


def settle(cid: int, seconds: float = 1.0) -> None:
    for _ in range(int(240 * seconds)):
        p.stepSimulation(physicsClientId=cid)


def pose(cid: int, body: int) -> tuple[np.ndarray, float]:
    pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
    rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return np.array(pos), math.degrees(math.acos(min(1.0, rot[2, 2])))


def add_plane(cid: int) -> int:
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
    return p.createMultiBody(0, plane, physicsClientId=cid)


def aabb_padding(cid: int) -> np.ndarray:
    """What getAABB adds around a convex mesh: measured on a known 0.1 m cube mesh of our own."""
    cube = shape_asset("block")  # 0.07 m cube, scaled to 0.1
    body = spawn(cid, cube, (5, 5, 5), mass=0.0, scale=(0.1 / 0.07,) * 3)
    lo, hi = p.getAABB(body, physicsClientId=cid)
    p.removeBody(body, physicsClientId=cid)
    return np.subtract(hi, lo) - 0.1


def parse_obj(path: Path) -> dict:
    """Minimal OBJ reader: vertices, uvs, normals, faces (as lists of (v, vt, vn) 0-based, -1 when absent) and
    the `o` block each vertex and face belongs to."""
    out = {"v": [], "vt": [], "vn": [], "f": [], "v_block": [], "f_block": [], "blocks": []}
    for line in path.read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        tag, *rest = line.split()
        if tag == "o":
            out["blocks"].append(rest[0])
        elif tag in ("v", "vt", "vn"):
            out[tag].append([float(x) for x in rest])
            if tag == "v":
                out["v_block"].append(len(out["blocks"]) - 1)
        elif tag == "f":
            corners = []
            for c in rest:
                parts = (c.split("/") + ["", ""])[:3]
                corners.append(tuple(int(x) - 1 if x else -1 for x in parts))
            out["f"].append(corners)
            out["f_block"].append(len(out["blocks"]) - 1)
    for key in ("v", "vt", "vn"):
        out[key] = np.array(out[key], float)
    return out


# ----------------------------------------------------------------------------- registry and API


def test_registry_matches_vima():
    assert len(SHAPES) == 29
    cats = {c: sorted(n for n, s in SHAPES.items() if s.category == c)
            for c in ("dragged", "box", "base", "sweep")}
    assert len(cats["dragged"]) == 18 and len(cats["box"]) == 3 and len(cats["base"]) == 6
    assert cats["sweep"] == ["line", "three-sided rectangle"]
    assert cats["base"] == ["bowl", "container", "frame", "pallet", "pan", "square"]
    for name, spec in SHAPES.items():
        assert spec.name == name
        assert 0 < spec.symmetry <= 2 * math.pi
        assert (spec.mass == 0.0) == (spec.category in ("base", "sweep"))
    assert SHAPES["block"].symmetry == pytest.approx(math.pi / 2)
    assert SHAPES["triangle"].symmetry == pytest.approx(2 * math.pi / 3)
    assert SHAPES["star"].symmetry == pytest.approx(2 * math.pi / 5)
    assert SHAPES["letter R"].symmetry == pytest.approx(2 * math.pi)
    assert {n for n, s in SHAPES.items() if s.profile == "square-like"} == {
        "block", "shorter block", "pallet", "frame", "container", "square"}
    assert {n for n, s in SHAPES.items() if s.profile == "circle-like"} == {"bowl", "ring", "round", "pan"}
    assert SHAPES["block"].size == (0.07, 0.07, 0.07)
    assert SHAPES["shorter block"].size == (0.07, 0.07, 0.03)
    assert SHAPES["small block"].size == (0.03, 0.03, 0.03)
    assert set(shapes.VIMA_NOMINAL_SIZE) == set(SHAPES)


def test_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match="letter A"):
        shape_asset("letter Z")


def test_cache_dir_follows_env(monkeypatch, tmp_path):
    monkeypatch.setenv("VIMAGEN_CACHE", str(tmp_path))
    version = shapes.cache_dir().parent.name
    assert shapes.cache_dir() == tmp_path / "assets" / version / "shapes"
    monkeypatch.delenv("VIMAGEN_CACHE")
    default = Path.home() / ".cache" / "vimagen" / "assets" / version / "shapes"
    assert shapes.cache_dir() == default


def test_piece_counts_are_modest(assets):
    for name, asset in assets.items():
        blocks = parse_obj(asset.collision_path)["blocks"]
        assert 1 <= len(blocks) <= 20, name
    assert len(parse_obj(assets["ring"].collision_path)["blocks"]) == 16
    assert len(parse_obj(assets["star"].collision_path)["blocks"]) == 6


# ----------------------------------------------------------------------------- mesh structure


@pytest.mark.parametrize("name", list(SHAPES))
def test_collision_pieces_are_closed_convex_polyhedra(assets, name):
    obj = parse_obj(assets[name].collision_path)
    v, vblock = obj["v"], np.array(obj["v_block"])
    for b in range(len(obj["blocks"])):
        idx = set(np.flatnonzero(vblock == b))
        faces = [[c[0] for c in f] for f, fb in zip(obj["f"], obj["f_block"]) if fb == b]
        assert faces and all(set(f) <= idx for f in faces), "faces must use their own piece's vertices"
        assert set().union(*map(set, faces)) == idx, "every vertex of a piece is used"
        edges = {}
        for f in faces:
            for i in range(len(f)):
                e = (f[i], f[(i + 1) % len(f)])
                edges[e] = edges.get(e, 0) + 1
        assert all(n == 1 and edges.get((e[1], e[0])) == 1 for e, n in edges.items()), "closed and oriented"
        pts = v[sorted(idx)]
        for f in faces:
            a, b_, c = v[f[0]], v[f[1]], v[f[2]]
            n = np.cross(b_ - a, c - a)
            assert np.linalg.norm(n) > 0
            n /= np.linalg.norm(n)
            # 2 um: coordinates are written with 6 decimals, which bends the flared bowl and pan quads a bit
            assert np.all((pts - a) @ n <= 2e-6), "convex, normals outward"


@pytest.mark.parametrize("name", list(SHAPES))
def test_visual_mesh_is_well_formed(assets, name):
    obj = parse_obj(assets[name].visual_path)
    col = parse_obj(assets[name].collision_path)
    assert obj["f"] and all(len(f) == 3 and min(map(min, f)) >= 0 for f in obj["f"]), "textured triangles"
    assert np.all((obj["vt"] >= -1e-9) & (obj["vt"] <= 1 + 1e-9))
    assert np.allclose(np.linalg.norm(obj["vn"], axis=1), 1, atol=1e-5)
    # the visual and collision meshes have the same bounding box, which is the spec's size
    for mesh in (obj, col):
        ext = mesh["v"].max(axis=0) - mesh["v"].min(axis=0)
        assert np.allclose(ext, SHAPES[name].size, atol=2e-6), (name, ext)
    z = obj["v"][:, 2]
    assert z.min() == pytest.approx(-z.max(), abs=1e-6), "z centred"
    if SHAPES[name].category in ("dragged", "box"):  # extruded: the visual mesh is watertight
        edges = {}
        for f in obj["f"]:
            for i in range(3):
                e = (f[i][0], f[(i + 1) % 3][0])
                edges[e] = edges.get(e, 0) + 1
        assert all(n == 1 and edges.get((e[1], e[0])) == 1 for e, n in edges.items()), "watertight"
        # each face's stored normal agrees with its winding
        for f in obj["f"][:: max(1, len(obj["f"]) // 50)]:
            a, b, c = (obj["v"][k[0]] for k in f)
            assert np.dot(np.cross(b - a, c - a), obj["vn"][f[0][2]]) > 0


def top_cap_mask(asset: ShapeAsset, px: float = 5e-4, yaw: float = 0.0) -> np.ndarray:
    """Rasterise the upward faces of the visual mesh (at 0.5 mm per pixel), optionally turned by yaw."""
    obj = parse_obj(asset.visual_path)
    v = obj["v"][:, :2]
    c, s = math.cos(yaw), math.sin(yaw)
    v = v @ np.array([[c, s], [-s, c]])
    half = 0.14
    mask = np.zeros((int(2 * half / px), int(2 * half / px)), np.uint8)
    for f in obj["f"]:
        if obj["vn"][f[0][2]][2] > 0.99:
            tri = np.round((v[[k[0] for k in f]] + half) / px * 16).astype(np.int32)
            cv2.fillPoly(mask, [tri], 1, lineType=cv2.LINE_8, shift=4)
    return mask


@pytest.mark.parametrize("name", [n for n in RESTING if SHAPES[n].symmetry < 2 * math.pi - 1e-6])
def test_symmetric_shapes_turn_about_their_origin(assets, name):
    """Turning by the declared symmetry maps the outline onto itself, so the origin is the symmetry centre."""
    a = top_cap_mask(assets[name]).astype(bool)
    b = top_cap_mask(assets[name], yaw=SHAPES[name].symmetry).astype(bool)
    assert (a & b).sum() / (a | b).sum() > 0.97


@pytest.mark.parametrize("name", RESTING)
def test_centre_of_mass_is_the_origin(assets, name):
    mask = top_cap_mask(assets[name]).astype(float)
    rows, cols = np.nonzero(mask)  # columns follow world x, rows world y
    centre = (np.array([cols.mean(), rows.mean()]) + 0.5) * 5e-4 - 0.14
    assert np.all(np.abs(centre) < 1.5e-3), centre


def test_ring_letters_and_frames_have_holes(assets):
    def holes(name):
        """(holes, outer contours) of the top view; closing first seals pixel gaps between fan triangles."""
        mask = cv2.morphologyEx(top_cap_mask(assets[name]), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
        big = [h for c, h in zip(contours, hierarchy[0]) if cv2.contourArea(c) > 40]  # > 10 mm2
        return sum(1 for h in big if h[3] >= 0), sum(1 for h in big if h[3] < 0)

    assert holes("ring") == (1, 1)
    assert holes("letter A") == (1, 1)
    assert holes("letter R") == (1, 1)
    for name in ("letter E", "letter G", "letter M", "letter T", "letter V", "round", "star", "flower",
                 "heart", "L-shaped block", "cross"):
        assert holes(name) == (0, 1), name
    assert holes("frame") == (1, 1) and holes("square") == (1, 1) and holes("three-sided rectangle") == (0, 1)


# ----------------------------------------------------------------------------- PyBullet


@pytest.mark.parametrize("name", list(SHAPES))
def test_loads_with_spec_size(assets, client, name):
    pad = aabb_padding(client)
    for scale in ((1.0, 1.0, 1.0), (1.5, 0.8, 1.2)):
        body = spawn(client, assets[name], (0, 0, 1), mass=0.0, scale=scale, visual=True)
        lo, hi = p.getAABB(body, physicsClientId=client)
        extent = np.subtract(hi, lo) - pad
        assert np.allclose(extent, np.multiply(SHAPES[name].size, scale), atol=2e-3), (name, extent)
        p.removeBody(body, physicsClientId=client)
    # one convex hull per `o` block: PyBullet builds a compound, so concave shapes keep their holes
    body = spawn(client, assets[name], (0, 0, 2), mass=0.0)
    pieces = p.getCollisionShapeData(body, -1, physicsClientId=client)
    assert len(pieces) == len(parse_obj(assets[name].collision_path)["blocks"])


@pytest.mark.parametrize("name", RESTING)
def test_dropped_shape_rests_flat(assets, client, name):
    add_plane(client)
    h = SHAPES[name].size[2]
    body = spawn(client, assets[name], (0.0, 0.0, h / 2 + 0.01), yaw=0.3)
    settle(client, 1.0)
    pos, tilt = pose(client, body)
    assert pos[2] == pytest.approx(h / 2, abs=2e-3)  # PyBullet's 1 mm margin lifts it slightly
    assert tilt < 2.0
    assert np.linalg.norm(pos[:2]) < 3e-3
    lin, _ = p.getBaseVelocity(body, physicsClientId=client)
    assert np.linalg.norm(lin) < 1e-2


def test_block_stacks_on_block(assets, client):
    add_plane(client)
    lower = spawn(client, assets["block"], (0, 0, 0.035))
    upper = spawn(client, assets["block"], (0.01, 0.005, 0.07 + 0.035 + 0.01), yaw=0.4)
    settle(client, 1.5)
    (lp, lt), (up, ut) = pose(client, lower), pose(client, upper)
    assert lp[2] == pytest.approx(0.035, abs=2e-3) and up[2] == pytest.approx(0.105, abs=4e-3)
    assert lt < 2 and ut < 2
    assert np.linalg.norm(up[:2] - (0.01, 0.005)) < 5e-3


@pytest.mark.parametrize("base", RECEPTACLES)
@pytest.mark.parametrize("name", DRAGGED)
def test_receptacle_keeps_dropped_shape(assets, client, base, name):
    add_plane(client)
    hb = SHAPES[base].size[2]
    spawn(client, assets[base], (0, 0, hb / 2))  # fixed: mass 0
    h = SHAPES[name].size[2]
    body = spawn(client, assets[name], (0.01, -0.008, hb + h / 2 + 0.01), yaw=0.5)
    settle(client, 1.5)
    pos, _ = pose(client, body)
    # inside the footprint of the receiving part, and lower than it would lie on a lid over the rim (a hollow
    # compound, not one filled hull); shapes wider than the floor may rest tilted against the wall
    if base == "container":
        assert np.all(np.abs(pos[:2]) < 0.08)
    else:
        radius = 0.085 if base == "bowl" else 0.08
        assert np.linalg.norm(pos[:2]) < radius
    assert pos[2] < hb + h / 2 - 3e-3, f"{name} rests at z={pos[2]:.3f} on the {base} of height {hb}"


@pytest.mark.parametrize("base", RECEPTACLES)
def test_round_lies_flat_on_the_floor(assets, client, base):
    """A disc narrower than the floor lies flat on it: floor and walls are separate pieces."""
    add_plane(client)
    hb = SHAPES[base].size[2]
    spawn(client, assets[base], (0, 0, hb / 2))
    h = SHAPES["round"].size[2]
    body = spawn(client, assets["round"], (0, 0, hb + h / 2 + 0.01))
    settle(client, 1.0)
    pos, tilt = pose(client, body)
    floor = {"bowl": 0.005, "container": 0.004, "pan": 0.004}[base]
    assert pos[2] == pytest.approx(floor + h / 2, abs=3e-3) and tilt < 2


# ----------------------------------------------------------------------------- determinism


def test_files_are_byte_identical_on_regeneration(assets, tmp_path):
    again = {name: shapes.write_shape(name, tmp_path / "again") for name in SHAPES}
    code = ("import sys; from pathlib import Path; from vimagen.sim import shapes; "
            "[shapes.write_shape(n, Path(sys.argv[1])) for n in shapes.SHAPES]")
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "fresh")], check=True, cwd=root,
                   env={**os.environ, "PYTHONPATH": str(root)})
    for name, asset in assets.items():
        for attr in ("visual_path", "collision_path"):
            first = getattr(asset, attr).read_bytes()
            assert getattr(again[name], attr).read_bytes() == first, name
            assert (tmp_path / "fresh" / getattr(asset, attr).name).read_bytes() == first, name
    assert not list((tmp_path / "again").glob(".*.tmp")), "no temporary files left behind"


# ----------------------------------------------------------------------------- rendering


def checker_png(tmp_path) -> Path:
    """A two-colour (red and yellow) checker PNG."""
    path = tmp_path / "checker.png"
    tile = np.zeros((64, 64, 3), np.uint8)
    tile[:] = (60, 80, 230)  # BGR red
    tile[(np.arange(64)[:, None] // 16 + np.arange(64)[None] // 16) % 2 == 1] = (70, 200, 240)  # yellow
    cv2.imwrite(str(path), tile)
    return path


def render_top(cid: int, size_px: int, span: float, target=(0, 0, 0)):
    """Orthographic-like top view: +y to the right, +x downward (as the top camera)."""
    eye = (target[0], target[1], 5.0)
    view = p.computeViewMatrix(eye, target, (-1, 0, 0), physicsClientId=cid)
    fov = math.degrees(2 * math.atan(span / 2 / (5.0 - target[2])))
    proj = p.computeProjectionMatrixFOV(fov, 1.0, 4.0, 6.0, physicsClientId=cid)
    _, _, rgba, _, seg = p.getCameraImage(size_px, size_px, view, proj, renderer=p.ER_TINY_RENDERER,
                                          lightDirection=(1, 0.4, 2), physicsClientId=cid)
    rgb = np.asarray(rgba, np.uint8).reshape(size_px, size_px, 4)[:, :, :3]
    return rgb, np.asarray(seg, np.int32).reshape(size_px, size_px)


def test_textured_shape_renders(assets, client, tmp_path):
    texture = p.loadTexture(str(checker_png(tmp_path)), physicsClientId=client)
    body = spawn(client, assets["letter A"], (0, 0, SHAPES["letter A"].size[2] / 2), mass=0.0, visual=True)
    p.changeVisualShape(body, -1, rgbaColor=(1, 1, 1, 1), textureUniqueId=texture, physicsClientId=client)
    rgb, seg = render_top(client, 128, 0.16)
    mask = (seg & ((1 << 24) - 1)) == body
    assert mask.sum() > 0.15 * mask.size
    colours = rgb[mask].astype(int)
    redness = colours[:, 0] - colours[:, 1]
    assert (redness > 80).mean() > 0.2 and (redness < 60).mean() > 0.2, "both checker colours visible"
    # as VIMA's mesh at yaw 0 the letter lies on its right side: its apex (right of the image) is narrower than
    # its feet
    cols = np.flatnonzero(mask.any(axis=0))
    assert mask[:, cols[-1] - 3].sum() < mask[:, cols[0] + 3].sum()


def test_grid_of_all_shapes(assets, client, tmp_path):
    """Render every shape from above into /tmp/shapes_grid.png (look at it), and check each one shows."""
    png = str(checker_png(tmp_path))
    tile, cols = 160, 6
    names = list(SHAPES)
    grid = np.full((tile * math.ceil(len(names) / cols), tile * cols, 3), 255, np.uint8)
    for i, name in enumerate(names):
        p.resetSimulation(physicsClientId=client)  # also drops textures: load it again
        texture = p.loadTexture(png, physicsClientId=client)
        span = max(0.16, max(SHAPES[name].size[:2]) * 1.15)
        body = spawn(client, assets[name], (0, 0, SHAPES[name].size[2] / 2), mass=0.0, visual=True)
        p.changeVisualShape(body, -1, rgbaColor=(1, 1, 1, 1), textureUniqueId=texture, physicsClientId=client)
        rgb, seg = render_top(client, tile, span)
        mask = (seg & ((1 << 24) - 1)) == body
        assert mask.sum() > 100, name
        img = np.where(mask[..., None], rgb, 235).astype(np.uint8)
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
        label = f"{name} ({span * 100:.0f}cm)"
        cv2.putText(img, label, (3, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (0, 0, 0), 1, cv2.LINE_AA)
        r, c = divmod(i, cols)
        grid[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile] = img
    cv2.imwrite(str(GRID_PATH), grid)
    assert GRID_PATH.exists()


def _top_cap_uv(asset: ShapeAsset) -> tuple[np.ndarray, np.ndarray]:
    """World xy and texture uv of the top cap's corners."""
    obj = parse_obj(asset.visual_path)
    top = asset.spec.size[2] / 2 - 1e-6
    corners = {c for f in obj["f"] if all(obj["v"][c[0]][2] > top for c in f) for c in f}
    return (np.array([obj["v"][v][:2] for v, _, _ in corners]), np.array([obj["vt"][t] for _, t, _ in corners]))


@pytest.mark.parametrize("name", [n for n, s in SHAPES.items() if s.category == "dragged" and "block" not in n])
def test_kit_shapes_show_a_third_of_the_texture_like_vimas(assets, name):
    """VIMA's kit meshes show about a third of the image across the shape (15-60 % of the image along each texture
    axis), one planar projection over the whole top: uv is an affine function of xy."""
    xy, uv = _top_cap_uv(assets[name])
    fit, *_ = np.linalg.lstsq(np.c_[xy, np.ones(len(xy))], uv, rcond=None)
    assert np.abs(np.c_[xy, np.ones(len(xy))] @ fit - uv).max() < 0.01, "one planar projection (edges kept inside)"
    span = uv.max(axis=0) - uv.min(axis=0)
    assert ((0.15 < span) & (span < 0.6)).all(), span


def test_block_top_shows_the_image_corner_as_tinyrenderer_boxes(assets):
    xy, uv = _top_cap_uv(assets["block"])
    assert uv[:, 0].min() == pytest.approx(0.75) and uv[:, 0].max() == pytest.approx(1.0)
    assert uv[:, 1].min() == pytest.approx(0.0) and uv[:, 1].max() == pytest.approx(0.25)
    assert uv[np.argmax(xy[:, 0]), 0] == pytest.approx(1.0), "u grows along +x"
