"""One episode's page, for an evaluated episode and a generated one alike: the prompt with its asset images inline,
then per step the observation with the step's action drawn by `vimagen show`'s own code (vimagen/show.py), and for
an evaluated step what the policy wrote (exactly, escaped by the template), whether it parsed, its error and its
latency; last the scene after the last action where the record kept it.

A page is written once: its images first, the page last, so a page on disk means the episode is complete and a
resumed report skips it.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field

from vimagen.report.site import DamagedInput, Site
from vimagen.show import DamagedEpisode, drawn_observation, legend, rotation_degrees, views
from vimagen.sim.effectors import END_EFFECTORS, SPATULA

_ASSET_TAG = re.compile(r"\{([A-Za-z0-9_]+)\}")  # a prompt's placeholder, e.g. {dragged_obj}
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
LEGEND_WIDTH = 4 * 256 + 3 * 6  # the contact sheet's width


@dataclass(frozen=True)
class Picture:
    src: str  # relative to the page that shows it
    label: str


@dataclass
class StepView:
    """One step: the observation it acted on, and (evaluations) what the policy answered and how it was read."""

    number: int  # 1-based, as the drawn mark and the answer's "Step k" count
    pictures: list[Picture]
    action: str | None  # the action drawn, in table metres; None: no action came of this step
    answer: str | None = None  # None: a generated episode (no policy)
    parse: str | None = None  # "parsed", or the parser's message
    random_action: bool = False
    policy_error: str | None = None
    latency_ms: float | None = None


@dataclass
class EpisodeView:
    episode_id: str
    facts: list[tuple[str, str]]
    prompt: list[tuple[str, Picture | None]]  # text pieces and asset images, in the prompt's order
    assets: list[tuple[str, str, str, list[Picture]]]  # name, type, objects, images
    objects: list[tuple[int, str, str]]  # id, texture and shape, role
    steps: list[StepView]
    final: list[Picture] = field(default_factory=list)
    legend: str = ""


def page_name(episode_id: str) -> str:
    """Where an episode's page lies, relative to its report's index."""
    return f"episodes/{_UNSAFE.sub('_', episode_id)}.html"


def thumbnail(episode_id: str) -> str:
    """The first observation's front view (with its action), relative to the index: the episode list's picture."""
    return f"episodes/{_UNSAFE.sub('_', episode_id)}/obs0-front.png"


def effector(row: dict) -> str:
    value = row.get("end_effector")
    return END_EFFECTORS[value] if isinstance(value, int) else str(value)


def action_text(action: dict, end_effector: str) -> str:
    (x0, y0), (x1, y1) = action["pose0_position"][:2], action["pose1_position"][:2]
    if end_effector == SPATULA:
        return f"sweep from ({x0:.3f}, {y0:.3f}) to ({x1:.3f}, {y1:.3f}) m"
    turn = rotation_degrees(action)
    return f"pick at ({x0:.3f}, {y0:.3f}), place at ({x1:.3f}, {y1:.3f}) m" + (f", turn {turn:+d} deg" if turn else "")


def write_legend(site: Site, end_effector: str) -> str:
    """The legend of the marks (show.legend), once per site and end effector; its path from the site's root."""
    rel = f"static/legend-{end_effector}.png"
    top = Site(site.root, "", site.env)
    if not top.exists(rel):
        top.png(rel, legend(LEGEND_WIDTH, end_effector))
    return rel


def write_episode(site: Site, row: dict, facts: list[tuple[str, str]], back: str) -> None:
    """Write the page of episode `row` (all columns of a shard's row) and its images, unless it is there."""
    rel = page_name(row["episode_id"])
    if site.exists(rel):
        return
    folder = rel.removesuffix(".html")
    local = folder.rsplit("/", 1)[-1]  # the images' folder, relative to the page
    end_effector = effector(row)
    records = row.get("step_records")  # None: a generated episode
    acted = [s.get("action") for s in records] if records is not None else list(row["actions"])
    observations = row["observations"]

    def save(name: str, data: bytes, label: str) -> Picture:  # a recorded PNG as it is: no decode, no encode
        site.write(f"{folder}/{name}", data)
        return Picture(f"{local}/{name}", label)

    assets = []
    pictures: dict[str, Picture] = {}
    for a in row["prompt_assets"]:
        shots = [save(f"asset-{_UNSAFE.sub('_', a['name'])}-{v}.png", a[f"rgb_{v}"]["bytes"], v) for v in views(a)]
        pictures.setdefault(a["name"], shots[0] if shots else None)
        objects = ", ".join(f"{o['texture']} {o['shape']}" for o in a["objects"])
        assets.append((a["name"], a["type"], objects, shots))
    steps = []
    for t, action in enumerate(acted):
        shots = []
        if t < len(observations):
            for v in views(observations[t]):
                try:
                    drawn = drawn_observation(observations[t], v, action, t)
                except DamagedEpisode as err:
                    raise DamagedInput(f"episode {row['episode_id']} of the input is damaged ({err}); generate (or "
                                      "evaluate) the shard that holds it again") from None
                site.png(f"{folder}/obs{t}-{v}.png", drawn)
                shots.append(Picture(f"{local}/obs{t}-{v}.png", f"observation {t} {v}"))
        step = StepView(t + 1, shots, None if action is None else action_text(action, end_effector))
        if records is not None:
            s = records[t]
            step.answer, step.random_action, step.policy_error = s["answer"], s["random_action"], s["policy_error"]
            step.parse = None if s["policy_error"] else (s["parse_error"] or "parsed")
            step.latency_ms = 1000 * s["latency_s"]
        steps.append(step)
    final = []
    if len(observations) > len(acted):  # the scene after the last action (generated, or `eval --record full`)
        t = len(acted)
        final = [save(f"obs{t}-{v}.png", observations[t][f"rgb_{v}"]["bytes"], f"observation {t} {v}")
                 for v in views(observations[t])]
    prompt = []
    for i, piece in enumerate(_ASSET_TAG.split(row["prompt"])):
        if i % 2 == 0:
            prompt.append((piece, None))
        else:
            prompt.append(("{" + piece + "}", pictures.get(piece)))
    info = json.loads(row.get("task_info") or "{}")
    facts = [("task", row["task"]), ("partition", row["partition"]), ("seed", str(row["seed"]))] + facts \
        + [(k.replace("_", " "), str(v)) for k, v in sorted(info.items())]
    objects = [(o["obj_id"], f"{o['texture']} {o['shape']}", o["role"]) for o in row["objects"]]
    legend_rel = write_legend(site, end_effector)
    view = EpisodeView(row["episode_id"], facts, prompt, assets, objects, steps, final,
                       site.up(rel) + legend_rel)
    site.page(rel, "episode.html", episode=view, back=back, title=row["episode_id"])
