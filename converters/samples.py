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
from .formats import ANSWER_MODES, IMAGE_ORDERS, INBC, LITEVLP_M, MAIN_FORMATS, SINGLE_IMAGE_FORMATS  # noqa: F401  (re-exported)
from .perception import Perception
from .scenes import Detections, Located, locate, scene_text
from .templates import ACTION_FORMAT, HISTORY_PREFIX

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


class Describer:
    """The detections of one episode's images, each located once by the perception's detector for that image
    (the loop of `vimagen eval` keeps one per episode while observations are added)."""

    def __init__(self, ep: EpisodeRecord, perception: Perception):
        self.ep = ep
        self.perception = perception
        self._assets: dict[str, tuple[Located, ...]] = {}
        self._frames: dict[int, tuple[Located, ...]] = {}

    def asset(self, asset: AssetRecord) -> tuple[Located, ...]:
        if asset.name not in self._assets:
            detector = self.perception.for_asset(self.ep, asset.name)
            self._assets[asset.name] = tuple(asset_located(asset, detector))
        return self._assets[asset.name]

    def frame(self, t: int) -> tuple[Located, ...]:
        if t not in self._frames:
            detector = self.perception.for_observation(self.ep, t)
            self._frames[t] = tuple(locate(detector, self.ep.frames[t].segm_array(), self.ep.objects))
        return self._frames[t]

    def detections(self, step: int) -> Detections:
        """Every prompt asset and every observation 0..step."""
        return Detections({a.name: self.asset(a) for a in self.ep.assets},
                          {t: self.frame(t) for t in range(step + 1)})


def asset_text(asset: AssetRecord, located: tuple[Located, ...] | None) -> str:
    """What replaces the asset's {placeholder}: inBC (no detections) names the object or keeps the placeholder
    name; D-inBC gives the object with its box, or the scene's objects with theirs."""
    if asset.type == "scene":
        return asset.name if located is None else scene_text(list(located))
    obj = asset.objects[0]
    if located is None:
        return obj.text
    found = [item for item in located if item.obj.obj_id == obj.obj_id]
    return found[0].text if found else obj.text


def rewrite_prompt(ep: EpisodeRecord, describer: Describer | None, tokens: dict[str, str] | None = None) -> str:
    """The task prompt with every {placeholder} rewritten; `tokens` prefix a placeholder's text (images)."""
    prompt = ep.prompt
    for asset in ep.assets:
        text = (tokens or {}).get(asset.name, "") + asset_text(asset, describer and describer.asset(asset))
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


@dataclass(frozen=True)
class StepRequest:
    """What a model sees before action `step`: its images and the human turn (and, when asked, the detections
    behind the text)."""

    images: list[ImageRef]
    human: str
    detections: Detections | None = None


def step_request(
    ep: EpisodeRecord,
    fmt: str,
    step: int,
    acts: list[str],
    describer: Describer,
    image_order: str = "collection",
    max_history: int = 4,
    with_detections: bool = False,
    history: list[str] | None = None,
    seen: list[int] | None = None,
) -> StepRequest:
    """The request of action `step` of `ep` in format `fmt` (one of MAIN_FORMATS): the one function that writes
    the human turn and images of every training sample and of every step `vimagen eval` asks a policy.

    `acts` holds at least the texts of actions 0..step-1 (the history); `ep.frames` at least observations
    0..step. `describer` locates the objects (and caches the episode's detections between steps). `history`
    replaces the history `acts[:step]` (a retry sample's holds misses more, see converters.retries); litevlp-m
    then needs `seen`, the observation each of its steps was asked with and the current one last (indexes of
    `ep.frames`, one more than `history`): a miss leaves the scene as it was, so an observation repeats."""
    action_format = ACTION_FORMAT[ep.end_effector]
    detections = describer.detections(step) if with_detections else None
    if fmt != LITEVLP_M:
        prompt = rewrite_prompt(ep, None if fmt == INBC else describer)
        head = "<image0>\n<task>" + prompt + "</task>\n" + action_format
        done = history_text(acts, step) if history is None else history_text(history, len(history))
        return StepRequest([frame_image(ep, step, "current")], head + done, detections)
    if history is None:
        history, seen = acts[:step], list(range(step + 1))
    elif seen is None or len(seen) != len(history) + 1:
        raise ValueError("litevlp-m shows the observation of every earlier step: a history given apart needs `seen`, "
                         "one observation more than its steps")

    goals = goal_assets(ep)
    interleaved = image_order == "interleaved"
    goal_tokens = {a.name: f"<image{k}>\n" for k, a in enumerate(goals)} if interleaved else None
    task = "<task>" + rewrite_prompt(ep, describer, goal_tokens) + "</task>\n" + action_format

    def token(k: int) -> str:
        return f"<image{k}>\n" if interleaved else ""

    n = len(history)
    shown = range(max(0, n - max_history), n)  # the earlier steps whose observation is an image
    images = (
        [asset_image(ep, a, "goal") for a in goals]
        + [frame_image(ep, seen[j], "history") for j in shown]
        + [frame_image(ep, seen[n], "current")]
    )
    k0 = len(goals)
    observed = "".join(
        LITEVLP_OBSERVATION.format(step=j + 1) + token(k0 + m) + scene_text(list(describer.frame(seen[j])))
        for m, j in enumerate(shown)
    )
    observed += LITEVLP_CURRENT + token(len(images) - 1) + scene_text(list(describer.frame(seen[n])))
    prefix = "" if interleaved else "".join(f"<image{k}>\n" for k in range(len(images)))
    return StepRequest(images, prefix + task + history_text(history, n) + observed, detections)


def main_samples(
    ep: EpisodeRecord,
    fmt: str,
    detector: Detector | Perception,
    answer: str = "multi",
    image_order: str = "collection",
    max_history: int = 4,
    describer: Describer | None = None,
) -> Iterator[Sample]:
    """One sample per action of the episode, in the format `fmt` (one of MAIN_FORMATS); `detector` may be a
    Perception (a detector with noise on chosen descriptions). `describer`, when given, is the episode's Describer
    (built with that perception) to locate the objects with, so that other samples of the episode reuse its
    detections (converters.retries)."""
    acts = episode_action_texts(ep)
    if describer is None:
        describer = Describer(ep, detector if isinstance(detector, Perception) else Perception(detector))
    for i in range(len(acts)):
        req = step_request(ep, fmt, i, acts, describer, image_order, max_history)
        yield Sample(f"{ep.key}_{i}", fmt, ep.task, ep.partition, ep.key, i, req.images, req.human,
                     answer_text(acts, i, answer))
