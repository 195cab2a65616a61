"""Contact sheet of one episode: the prompt, its assets, each observation in both views, actions drawn on them."""
from __future__ import annotations

import textwrap
from pathlib import Path

import cv2
import numpy as np

from vimagen.dataset import image
from vimagen.records import quaternion_yaw
from vimagen.sim.cameras import CAMERAS
from vimagen.sim.effectors import END_EFFECTORS, SPATULA
from vimagen.writers import write_bytes_atomic

_PAD = 6
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_PICK, _PLACE, _ARROW = (255, 60, 60), (40, 200, 255), (255, 255, 0)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")  # cv2 picks the encoding from the name
JPEG_QUALITY = 90


class DamagedEpisode(ValueError):
    """An image of the episode does not decode (a damaged shard)."""


def _image(cell: dict, what: str) -> np.ndarray:
    try:
        return image(cell)
    except (ValueError, cv2.error, TypeError):
        raise DamagedEpisode(f"its {what} image does not decode") from None


def _label(img: np.ndarray, text: str) -> np.ndarray:
    band = np.full((16, img.shape[1], 3), 255, np.uint8)
    cv2.putText(band, text[:48], (3, 12), _FONT, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    return np.vstack([band, img])


def rotation_degrees(action: dict) -> int:
    """How far the action turns the held object about +z, in whole degrees within [-180, 180)."""
    turn = np.degrees(quaternion_yaw(action["pose1_rotation"]) - quaternion_yaw(action["pose0_rotation"]))
    turn = (turn + 180.0) % 360.0 - 180.0  # the shorter way round
    return int(round(turn)) if np.isfinite(turn) else 0


def draw_action(img: np.ndarray, view: str, action: dict, k: int) -> None:
    """Draw action k (pick / sweep start, place / sweep end, the arrow between, its number and turn) on `img`, a
    frame of `view`, in place. `action` holds pose0/pose1 positions and rotations, as a shard's action does."""
    cam = CAMERAS[view]
    p0 = tuple(int(v) for v in cam.pixel(*action["pose0_position"]))
    p1 = tuple(int(v) for v in cam.pixel(*action["pose1_position"]))
    cv2.arrowedLine(img, p0, p1, _ARROW, 1, cv2.LINE_AA, tipLength=0.08)
    cv2.circle(img, p0, 4, _PICK, 1, cv2.LINE_AA)
    cv2.circle(img, p1, 4, _PLACE, 1, cv2.LINE_AA)
    turn = rotation_degrees(action)
    text = f"{k + 1}" + (f" rot {turn:+d}" if turn else "")
    cv2.putText(img, text, (p1[0] + 5, p1[1] - 5), _FONT, 0.35, _ARROW, 1, cv2.LINE_AA)


def _action_label(action: dict, k: int) -> str:
    turn = rotation_degrees(action)
    return f" -> action {k + 1}" + (f", rot {turn:+d} deg" if turn else "")


def legend(width: int, end_effector: str) -> np.ndarray:
    """A band saying what the marks drawn on the observations mean (sweep start/end for the spatula)."""
    start, end = ("sweep start", "sweep end") if end_effector == SPATULA else ("pick", "place")
    band = np.full((22, width, 3), 255, np.uint8)
    x = 6
    for colour, text in ((_PICK, start), (_PLACE, end)):
        cv2.circle(band, (x + 4, 11), 4, colour, 1, cv2.LINE_AA)
        cv2.putText(band, text, (x + 14, 15), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
        x += 24 + 9 * len(text)
    cv2.arrowedLine(band, (x, 11), (x + 28, 11), (170, 170, 0), 1, cv2.LINE_AA, tipLength=0.3)
    text = "action k (its number at the end)" + ("" if end_effector == SPATULA else
                                                  "; rot: the held object's turn in degrees, + is counter-clockwise "
                                                  "seen from above")
    cv2.putText(band, text, (x + 36, 15), _FONT, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    return band


def _row(tiles: list[np.ndarray], width: int) -> np.ndarray:
    h = max(t.shape[0] for t in tiles)
    row = np.full((h, width, 3), 255, np.uint8)
    x = 0
    for t in tiles:
        if x + t.shape[1] > width:
            break
        row[: t.shape[0], x: x + t.shape[1]] = t
        x += t.shape[1] + _PAD
    return row


def views(cells: dict) -> list[str]:
    """The views an observation or prompt asset holds: both, or the front alone (`vimagen eval --record policy`)."""
    return [v for v in ("front", "top") if cells.get(f"rgb_{v}") is not None]


def drawn_observation(obs: dict, view: str, action: dict | None, t: int) -> np.ndarray:
    """Observation t's `view` frame (RGB) with `action`, the action taken from it, drawn on it (none: as recorded).
    Raises DamagedEpisode when the frame does not decode."""
    img = _image(obs[f"rgb_{view}"], f"observation {t} {view}").copy()
    if action is not None:
        draw_action(img, view, action, t)
    return img


def contact_sheet(row: dict) -> np.ndarray:
    """An RGB image of the episode `row` (as read by vimagen.dataset)."""
    width = 4 * 256 + 3 * _PAD
    lines = [f"{row['episode_id']}  success={row['success']}  actions={len(row['actions'])}"]
    if row.get("policy"):  # an evaluated episode (vimagen eval): who acted and how it ended
        lines.append(f"policy {row['policy']} ({row.get('format')}, noise {row.get('noise') or 'none'}): "
                     f"{row.get('failure') or 'success'}"[:150])
    lines += textwrap.wrap(row["prompt"], 110)
    text = np.full((16 * len(lines) + 6, width, 3), 255, np.uint8)
    for i, line in enumerate(lines):
        cv2.putText(text, line, (4, 14 + 16 * i), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    effector = row.get("end_effector")
    blocks = [text, legend(width, END_EFFECTORS[effector] if isinstance(effector, int) else effector)]
    assets = [_label(_image(a[f"rgb_{v}"], f"prompt asset {a['name']} {v}"), f"{{{a['name']}}} {a['type']} {v}")
              for a in row["prompt_assets"] for v in views(a)]
    for i in range(0, len(assets), 4):
        blocks.append(_row(assets[i: i + 4], width))
    for t, obs in enumerate(row["observations"]):
        tiles = []
        for view in views(obs):
            img = drawn_observation(obs, view, row["actions"][t] if t < len(row["actions"]) else None, t)
            tiles.append(_label(img, f"obs {t} {view}" + (_action_label(row["actions"][t], t)
                                                          if t < len(row["actions"]) else "")))
        blocks.append(_row(tiles, width))
    return np.vstack([np.vstack([b, np.full((_PAD, width, 3), 255, np.uint8)]) for b in blocks])


def write_image(path: str | Path, rgb: np.ndarray) -> None:
    """Write `rgb` as PNG or JPEG, as the name says; the file appears complete or not at all."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in IMAGE_SUFFIXES:
        raise ValueError(f"{path}: give a .png or .jpg name")
    params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if suffix != ".png" else []
    ok, buf = cv2.imencode(suffix, rgb[:, :, ::-1], params)
    if not ok:
        raise ValueError(f"cannot encode the contact sheet as {suffix}")
    try:
        write_bytes_atomic(path, buf.tobytes())
    except OSError as err:  # name the file asked for, not the temporary
        raise OSError(err.errno, err.strerror, str(path)) from None
