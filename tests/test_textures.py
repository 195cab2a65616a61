"""Tests of vimagen.sim.textures: names and sets, exact colours, determinism, dark variants, PNG cache."""

import hashlib
import subprocess
import sys

import cv2
import numpy as np
import PIL.Image
import pytest

from vimagen.sim import textures as tx


def test_names_are_the_49_of_vima():
    assert len(tx.TEXTURES) == 49
    assert len(set(tx.TEXTURES)) == 49
    assert set(tx.PLAIN_COLOURS) <= set(tx.TEXTURES)
    assert "red and yellow stripe" in tx.TEXTURES and "yellow and red stripe" not in tx.TEXTURES
    assert "blue and purple polka dot" in tx.TEXTURES and "polka dot" in tx.TEXTURES
    assert sum(n.endswith(" stripe") for n in tx.TEXTURES) == 10
    assert sum(n.endswith(" polka dot") for n in tx.TEXTURES) == 10  # pairs; "polka dot" is the multicolour one
    assert sum(n.endswith(" swirl") for n in tx.TEXTURES) == 5
    assert sum(n.endswith(" paisley") for n in tx.TEXTURES) == 5


def test_texture_sets_are_disjoint_subsets():
    s1, s2 = set(tx.TEXTURE_SET_1), set(tx.TEXTURE_SET_2)
    assert (len(s1), len(s2)) == (len(tx.TEXTURE_SET_1), len(tx.TEXTURE_SET_2)) == (19, 20)
    assert s1 <= set(tx.TEXTURES) and s2 <= set(tx.TEXTURES)
    assert not s1 & s2


@pytest.mark.parametrize("name", sorted(tx.PLAIN_COLOURS))
def test_plain_colours_are_exact(name):
    img = tx.texture_image(name)
    assert (img == np.array(tx.PLAIN_COLOURS[name], np.uint8)).all()
    assert tx.mean_rgb(name) == tx.PLAIN_COLOURS[name]
    assert tx.PLAIN_COLOURS["red"] == (255, 87, 89) and tx.PLAIN_COLOURS["olive"] == (128, 128, 0)


@pytest.mark.parametrize("name", tx.TEXTURES)
def test_every_texture_is_a_square_rgb_tile(name):
    img = tx.texture_image(name)
    assert img.shape == (tx.SIZE, tx.SIZE, 3) and img.dtype == np.uint8
    assert not img.flags.writeable
    if name not in tx.PLAIN_COLOURS:
        assert img.reshape(-1, 3).std(axis=0).max() > 5, "a pattern should not be flat"


def test_same_bytes_every_run():
    names = ["granite", "magma", "red paisley", "blue swirl", "dark red and yellow stripe", "polka dot"]
    code = (
        "import hashlib; from vimagen.sim import textures as tx; "
        f"print(hashlib.sha256(b''.join(tx.texture_image(n).tobytes() for n in {names!r})).hexdigest())"
    )
    # Another process (its own hash seed and imports) against this one, before and after emptying the cache.
    run = [sys.executable, "-c", code]
    runs = {subprocess.run(run, capture_output=True, text=True, check=True).stdout.strip()}
    before = b"".join(tx.texture_image(n).tobytes() for n in names)
    tx.texture_image.cache_clear()
    after = b"".join(tx.texture_image(n).tobytes() for n in names)
    assert before == after and runs == {hashlib.sha256(before).hexdigest()}


def test_dark_names_follow_vima():
    assert tx.dark_name("red") == "dark red"
    assert tx.dark_name("red and yellow stripe") == "dark red and yellow stripe"
    assert tx.dark_name("dark red") == "dark red"
    assert tx.light_name("dark blue swirl") == "blue swirl"
    assert len(tx.DARKENABLE_TEXTURES) == 33
    assert all(tx.is_known(tx.dark_name(n)) for n in tx.DARKENABLE_TEXTURES)
    for no_dark in ("olive", "red paisley", "brick", "polka dot"):
        assert tx.is_known(no_dark) and not tx.is_known("dark " + no_dark)
        with pytest.raises(ValueError, match="no dark variant"):
            tx.dark_name(no_dark)
    assert not tx.is_known("dark dark red") and not tx.is_known("magenta")


def _value(img):
    return img.astype(np.float64).max(axis=-1)


@pytest.mark.parametrize("name", [n for n in tx.DARKENABLE_TEXTURES if n not in tx.SWIRLS])
def test_dark_variant_lowers_hsv_value_by_0_3(name):
    light, dark = tx.texture_image(name), tx.texture_image(tx.dark_name(name))
    drop = _value(light) - _value(dark)
    expected = np.minimum(_value(light), 0.3 * 255)
    assert np.abs(drop - expected).max() <= 1.0
    assert drop.mean() == pytest.approx(0.3 * 255, abs=1.0)  # no pattern colour here is darker than V = 0.3
    hsv_l = cv2.cvtColor(light, cv2.COLOR_RGB2HSV).astype(int)
    hsv_d = cv2.cvtColor(dark, cv2.COLOR_RGB2HSV).astype(int)
    if name in tx.PLAIN_COLOURS:  # hue and saturation kept
        assert abs(hsv_l[0, 0, 0] - hsv_d[0, 0, 0]) <= 2 and abs(hsv_l[0, 0, 1] - hsv_d[0, 0, 1]) <= 3


@pytest.mark.parametrize("name", tx.SWIRLS)
def test_dark_swirl_darkens_its_colour_and_keeps_its_white(name):
    light, dark = tx.texture_image(name), tx.texture_image(tx.dark_name(name))
    white = (light == 255).all(axis=-1)
    colour = np.array(tx.PLAIN_COLOURS[name.removesuffix(" swirl")], np.uint8)
    arm = (light == colour).all(axis=-1)
    assert 0.4 < white.mean() < 0.5 and 0.45 < arm.mean() < 0.55
    assert (dark[white] == 255).all()
    assert (dark[arm] == tx.texture_image("dark " + name.removesuffix(" swirl"))[0, 0]).all()


def test_dark_red_matches_vima_formula():
    import colorsys

    h, s, v = colorsys.rgb_to_hsv(*(c / 255 for c in tx.PLAIN_COLOURS["red"]))
    expected = tuple(round(c * 255) for c in colorsys.hsv_to_rgb(h, s, max(0.0, v - 0.3)))
    assert tx.mean_rgb("dark red") == expected


def test_texture_file_written_atomically_and_decodes(tmp_path, monkeypatch):
    monkeypatch.setenv("VIMAGEN_CACHE", str(tmp_path))
    assert tx.cache_dir() == tmp_path / "assets" / tx.cache_dir().parent.name / "textures"
    for name in ("tiger", "dark green swirl", "blue"):
        path = tx.texture_path(name)
        assert path.parent == tx.cache_dir() and path.suffix == ".tga" and " " not in path.name
        with PIL.Image.open(path) as image:
            decoded = np.asarray(image.convert("RGB"))
        if name == "blue":  # one colour: stored as a small tile of it (TinyRenderer samples the same colour)
            assert decoded.shape == (tx.UNIFORM_TILE, tx.UNIFORM_TILE, 3) and (decoded == tx.texture_image(name)[0, 0]).all()
        else:
            assert (decoded == tx.texture_image(name)).all()
        mtime = path.stat().st_mtime_ns
        assert tx.texture_path(name) == path and path.stat().st_mtime_ns == mtime  # not rewritten
    assert sorted(p.name for p in tx.cache_dir().iterdir()) == [
        "blue.tga",
        "dark_green_swirl.tga",
        "tiger.tga",
    ]


def test_cache_dir_default(monkeypatch, tmp_path):
    monkeypatch.delenv("VIMAGEN_CACHE", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    assert tx.cache_dir() == tmp_path / ".cache" / "vimagen" / "assets" / tx.cache_dir().parent.name / "textures"


@pytest.mark.parametrize("call", [tx.texture_image, tx.texture_path, tx.mean_rgb, tx.dark_name])
def test_unknown_name_raises_value_error_naming_valid_ones(call):
    with pytest.raises(ValueError, match="valid names: .*red and yellow stripe"):
        call("red and orange stripe")


def test_contact_sheet(tmp_path):
    names = tx.TEXTURES + tuple(tx.dark_name(n) for n in ("red", "blue and purple stripe", "purple swirl"))
    sheet = tx.contact_sheet(names)
    assert sheet.ndim == 3 and sheet.shape[2] == 3 and sheet.dtype == np.uint8
    assert cv2.imwrite(str(tmp_path / "sheet.png"), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))


def _share_of(img, rgb):
    return (img == np.array(rgb, np.uint8)).all(axis=-1).mean()


@pytest.mark.parametrize("name", tx.POLKA_DOT_PAIRS)
def test_polka_dot_pair_is_dots_of_the_first_colour_on_the_second(name):
    first, second = (tx.PLAIN_COLOURS[c] for c in name.removesuffix(" polka dot").split(" and "))
    img = tx.texture_image(name)
    ground, dots = _share_of(img, second), _share_of(img, first)
    assert ground > 0.75 and 0.15 < dots < 0.22  # as VIMA's: a fifth of the area in dots
    n_dots, _ = cv2.connectedComponents((img == np.array(first, np.uint8)).all(axis=-1).astype(np.uint8))
    assert 60 <= n_dots - 1 <= 85  # some seventy large dots in eleven staggered rows, as VIMA's image


def test_plain_polka_dot_is_black_dots_on_white():
    img = tx.texture_image("polka dot")
    assert _share_of(img, (255, 255, 255)) > 0.75 and 0.14 < (img.max(axis=-1) < 20).mean() < 0.2


@pytest.mark.parametrize("name", tx.STRIPES)
def test_stripes_are_twenty_vertical_bands_first_colour_first(name):
    first, second = (np.array(tx.PLAIN_COLOURS[c], np.uint8) for c in name.removesuffix(" stripe").split(" and "))
    img = tx.texture_image(name)
    assert (img == img[:1]).all()  # every row alike: the bands run down the image
    row = img[0]
    assert (row[0] == first).all() and (row[-1] == second).all()  # c1 at the left edge, as VIMA's images
    is_first = (np.abs(row.astype(int) - first).sum(axis=1) < 3).astype(int)
    assert np.count_nonzero(np.diff(is_first)) == tx.STRIPE_BANDS - 1 == 19
    assert 0.45 < is_first.mean() < 0.52


@pytest.mark.parametrize("name", tx.SWIRLS)
def test_swirl_is_a_twelve_armed_pinwheel_about_the_centre(name):
    img = tx.texture_image(name).astype(float)
    rgb = np.array(tx.PLAIN_COLOURS[name.removesuffix(" swirl")], float)
    colour = (255 - img).sum(axis=-1) > 0.5 * (255 - rgb).sum()  # nearer the colour than white
    assert 0.49 < colour.mean() < 0.55
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    for r in (0.15, 0.3, 0.45):  # twelve arms at every radius
        ring = colour[(tx.SIZE * (0.5 + r * np.sin(t))).astype(int), (tx.SIZE * (0.5 + r * np.cos(t))).astype(int)]
        assert np.count_nonzero(np.diff(ring.astype(int))) in (23, 24)


@pytest.mark.parametrize(
    "name, lo, hi",
    [("plastic", (215, 215, 215), (235, 235, 235)), ("checkerboard", (125, 120, 110), (145, 140, 130)),
     ("tiles", (125, 125, 118), (145, 145, 138)), ("granite", (165, 178, 172), (192, 205, 200)),
     ("polka dot", (200, 200, 200), (220, 220, 220)), ("tiger", (120, 75, 10), (150, 100, 30)),
     ("magma", (50, 10, 0), (85, 25, 12)), ("brick", (170, 110, 95), (195, 135, 118)),
     ("wooden", (200, 160, 110), (230, 185, 135))],
)  # fmt: skip
def test_picture_means_are_vima_like(name, lo, hi):
    mean = tx.texture_image(name).reshape(-1, 3).mean(axis=0)
    assert (mean >= lo).all() and (mean <= hi).all(), mean


def test_checkerboard_is_six_large_squares_across_light_first():
    grey = tx.texture_image("checkerboard").astype(float).mean(axis=-1)
    centres = [grey[int((i + 0.5) * tx.SIZE / 6), int((j + 0.5) * tx.SIZE / 6)] for i in range(6) for j in range(6)]
    light = np.array(centres).reshape(6, 6) > 130
    assert (light == (np.add.outer(range(6), range(6)) % 2 == 0)).all()


def test_rainbow_runs_from_magenta_at_the_top_to_red_at_the_bottom():
    img = tx.texture_image("rainbow")
    assert (img == img[:, :1]).all()  # constant along each row
    hue = cv2.cvtColor(img[:, :1], cv2.COLOR_RGB2HSV)[:, 0, 0].astype(int) * 2  # degrees
    assert 300 <= hue[2] <= 330 and hue[-2] <= 5 and 170 <= hue[int(0.45 * tx.SIZE)] <= 200  # cyan in the middle


def test_fidelity_rows_compare_the_top_view_with_a_reference(tmp_path, world):
    import importlib.util
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "fidelity_textures.py"
    spec = importlib.util.spec_from_file_location("fidelity_textures", path)
    ft = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ft)
    ref = tmp_path / "ref.json"
    textures = {"red": [239, 81, 83], "red and yellow polka dot": [0, 0, 0]}
    ref.write_text(
        json.dumps({"textures": {k: {"top_mean_rgb": v, "objects_measured": 1} for k, v in textures.items()}})
    )
    rows = {r["check"]: r for r in ft.texture_rows(ref, world)}
    assert set(rows) == {"texture red", "texture red and yellow polka dot"}
    assert all(set(r) == {"check", "ours", "vima", "delta", "target", "ok"} for r in rows.values())
    red = rows["texture red"]
    assert red["ok"] and red["delta"] <= 5 and red["vima"] == (239, 81, 83)
    dots = rows["texture red and yellow polka dot"]
    assert not dots["ok"] and dots["ours"][1] > 150  # a yellow ground: high green
    with pytest.raises(FileNotFoundError, match="--reference"):
        ft.reference_textures(tmp_path / "missing.json")
