"""The main conversation formats: one sample per recorded action.

- inbc / d-inbc: LLaRA's instruction-tuning behaviour cloning sets (d- = prompt assets described by their
  detection text), one front-view image (the observation before the action), the remaining actions as the
  answer ("multi").
- litevlp-s: LiteVLP's single-image variant, the same samples as d-inbc.
- litevlp-m: LiteVLP's multi-image variant: the scene-type prompt assets (goal images), up to `max_history`
  earlier observations and the current one, each with its detection text; image tokens collected at the start
  of the prompt ("collection") or each placed before its own detection text ("interleaved").
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from detectors import Detector

from .actions import anonymise, episode_action_texts
from .episodes import AssetRecord, EpisodeRecord
from .scenes import Located, locate, scene_text
from .templates import ACTION_FORMAT, HISTORY_PREFIX

MAIN_FORMATS = ("d-inbc", "inbc", "litevlp-s", "litevlp-m")
IMAGE_ORDERS = ("collection", "interleaved")
ANSWER_MODES = ("multi", "single")
LITEVLP_OBSERVATION = "\nObservation before step {step}: "
LITEVLP_CURRENT = "\nCurrent observation: "


@dataclass(frozen=True)
class ImageRef:
    """An image of a sample: PNG bytes, the file name LLaRA's layout gives it, and what it shows."""

    data: bytes
    path: str  # "<episode>/rgb_front/<t>.jpg" (observation t) or "<episode>/rgb_front/a_<name>.png" (asset)
    role: str  # "current" | "history" | "goal" | "observation" | "prompt_asset"


@dataclass
class Sample:
    id: str
    set: str  # the format, or the auxiliary set ("obj_det", ...)
    task: str
    partition: str
    episode: str
    step: int  # action index (main sets), observation index (aux), -1 for prompt-asset images
    images: list[ImageRef]
    human: str
    answer: str


def frame_image(ep: EpisodeRecord, t: int, role: str) -> ImageRef:
    return ImageRef(ep.frames[t].rgb, f"{ep.key}/rgb_front/{t}.jpg", role)


def asset_image(ep: EpisodeRecord, asset: AssetRecord, role: str) -> ImageRef:
    return ImageRef(asset.front.rgb, f"{ep.key}/rgb_front/a_{asset.name}.png", role)


def asset_located(asset: AssetRecord, detector: Detector) -> list[Located]:
    """The asset's objects where its own front segmentation shows them."""
    return locate(detector, asset.front.segm_array(), asset.objects)


def asset_text(asset: AssetRecord, detector: Detector | None) -> str:
    """What replaces the asset's {placeholder}: inBC (no detector) names the object or keeps the placeholder
    name; D-inBC gives the object with its box, or the scene's objects with theirs."""
    if asset.type == "scene":
        return asset.name if detector is None else scene_text(asset_located(asset, detector))
    obj = asset.objects[0]
    if detector is None:
        return obj.text
    found = [item for item in asset_located(asset, detector) if item.obj.obj_id == obj.obj_id]
    return found[0].text if found else obj.text


def rewrite_prompt(ep: EpisodeRecord, detector: Detector | None, tokens: dict[str, str] | None = None) -> str:
    """The task prompt with every {placeholder} rewritten; `tokens` prefix a placeholder's text (images)."""
    prompt = ep.prompt
    for asset in ep.assets:
        text = (tokens or {}).get(asset.name, "") + asset_text(asset, detector)
        prompt = prompt.replace("{" + asset.name + "}", text)
    return prompt


def goal_assets(ep: EpisodeRecord) -> list[AssetRecord]:
    """Scene-type prompt assets in the order the prompt names them (LiteVLP's goal images)."""
    named = [a for a in ep.assets if a.type == "scene" and "{" + a.name + "}" in ep.prompt]
    return sorted(named, key=lambda a: ep.prompt.index("{" + a.name + "}"))


def history_text(acts: list[str], step: int) -> str:
    """The history of the actions before `step` (objects anonymised): "\\nYou have finished: Step 1: ..."."""
    if step == 0:
        return ""
    return HISTORY_PREFIX + "\n".join(f"Step {j + 1}: {anonymise(acts[j])}" for j in range(step))


def answer_text(acts: list[str], step: int, mode: str) -> str:
    last = len(acts) if mode == "multi" else step + 1
    return "\n".join(f"Step {n + 1}: {acts[n]}" for n in range(step, last))


def main_samples(
    ep: EpisodeRecord,
    fmt: str,
    detector: Detector,
    answer: str = "multi",
    image_order: str = "collection",
    max_history: int = 4,
) -> Iterator[Sample]:
    """One sample per action of the episode, in the format `fmt` (one of MAIN_FORMATS)."""
    acts = episode_action_texts(ep)
    action_format = ACTION_FORMAT[ep.end_effector]

    def sample(step: int, images: list[ImageRef], human: str) -> Sample:
        return Sample(
            f"{ep.key}_{step}",
            fmt,
            ep.task,
            ep.partition,
            ep.key,
            step,
            images,
            human,
            answer_text(acts, step, answer),
        )

    if fmt != "litevlp-m":
        prompt = rewrite_prompt(ep, None if fmt == "inbc" else detector)
        head = "<image0>\n<task>" + prompt + "</task>\n" + action_format
        for i in range(len(acts)):
            yield sample(i, [frame_image(ep, i, "current")], head + history_text(acts, i))
        return

    goals = goal_assets(ep)
    interleaved = image_order == "interleaved"
    goal_tokens = {a.name: f"<image{k}>\n" for k, a in enumerate(goals)} if interleaved else None
    task = "<task>" + rewrite_prompt(ep, detector, goal_tokens) + "</task>\n" + action_format
    frame_scenes: dict[int, str] = {}

    def frame_scene(t: int) -> str:
        if t not in frame_scenes:
            frame_scenes[t] = scene_text(locate(detector, ep.frames[t].segm_array(), ep.objects))
        return frame_scenes[t]

    def token(k: int) -> str:
        return f"<image{k}>\n" if interleaved else ""

    for i in range(len(acts)):
        history = list(range(max(0, i - max_history), i))
        images = (
            [asset_image(ep, a, "goal") for a in goals]
            + [frame_image(ep, j, "history") for j in history]
            + [frame_image(ep, i, "current")]
        )
        k0 = len(goals)
        observed = "".join(
            LITEVLP_OBSERVATION.format(step=j + 1) + token(k0 + n) + frame_scene(j)
            for n, j in enumerate(history)
        )
        observed += LITEVLP_CURRENT + token(len(images) - 1) + frame_scene(i)
        prefix = "" if interleaved else "".join(f"<image{k}>\n" for k in range(len(images)))
        yield sample(i, images, prefix + task + history_text(acts, i) + observed)
