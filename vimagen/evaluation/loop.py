"""One evaluated episode: at every step the converters' own request, the policy's answer, the parser, the world.

Each step builds the request with `converters.samples.step_request` (the function that writes every training
sample), asks the policy, reads the answer with `converters.parse.first_action` and executes that action through
`vimagen.sim.episode.run_episode`, which checks success and failure after every action. An answer the parser
cannot read is recorded as a parse failure and ends the episode as failed; with `on_parse_error="random"` a random
action (LLaRA's fallback) is executed instead, and the failure is still counted. A policy that raises (its server
failed, or its own code) ends the episode as failed with "policy error: ..." as its reason: an outcome of its own,
never counted as a parse failure.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from converters.actions import action_text, written_action_text
from converters.episodes import AssetRecord, EpisodeRecord, ObjectName, View
from converters.formats import D_INBC, IMAGE_ORDERS, MAIN_FORMATS
from converters.geometry import X_BOUNDS, Y_BOUNDS
from converters.parse import AnswerError, first_step
from converters.perception import Perception
from converters.samples import Describer, step_request
from detectors import ExactDetector, NoiseSpec
from vimagen.evaluation.policies.base import OracleHint, Policy, PolicyUnreachable, Request
from vimagen.records import IDENTITY, Action, Episode, yaw_quaternion
from vimagen.rng import stable_hash
from vimagen.sim.episode import EpisodeState, run_episode
from vimagen.sim.world import VIEWS, World

PARSE_ERROR_MODES = ("fail", "random")
# What an evaluated episode's record holds: "policy", what the policy was shown (the front view of every observation
# it was asked on, and of the prompt assets); "full", what `vimagen generate` records (both views of every
# observation, the scene after the last action included). Success is read from the poses: the same either way.
RECORDS = ("policy", "full")
DEFAULT_MAX_STEPS = 8  # LLaRA's evaluation budget
BUDGET_SPENT = "step budget spent"
POLICY_ERROR = "policy error"


@dataclass(frozen=True)
class EvalOptions:
    """What decides the requests a policy gets and how its answers are used.

    Args:
        format: the conversation format of the requests (one of converters.samples.MAIN_FORMATS).
        max_steps: at most this many actions per episode (LLaRA: 8).
        on_parse_error: "fail" (the episode ends as failed) or "random" (LLaRA's random action).
        noise: detector noise on the request's descriptions (detectors.noise).
        image_order, max_history: litevlp-m's image layout, as in `vimagen convert`.
        record: what the episode's record holds, "policy" or "full" (see RECORDS).
    """

    format: str = D_INBC
    max_steps: int = DEFAULT_MAX_STEPS
    on_parse_error: str = "fail"
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    image_order: str = "collection"
    max_history: int = 4
    record: str = "policy"

    def __post_init__(self) -> None:
        if self.format not in MAIN_FORMATS:
            raise ValueError(f"unknown format {self.format!r}; choose one of {', '.join(MAIN_FORMATS)}")
        if self.max_steps < 1:
            raise ValueError(f"--max-steps must be at least 1 (got {self.max_steps})")
        if self.on_parse_error not in PARSE_ERROR_MODES:
            raise ValueError(f"unknown --on-parse-error {self.on_parse_error!r}; choose fail or random")
        if self.image_order not in IMAGE_ORDERS:
            raise ValueError(f"unknown --image-order {self.image_order!r}; choose one of {', '.join(IMAGE_ORDERS)}")
        if self.max_history < 0:
            raise ValueError(f"--max-history must be >= 0 (got {self.max_history})")
        if self.record not in RECORDS:
            raise ValueError(f"unknown --record {self.record!r}; choose policy (the front views the policy was "
                             "shown) or full (both views of every observation, the last one included)")


@dataclass
class StepRecord:
    """One step: the request's id, the answer, the action executed (None when none was) and what it cost
    (`latency_s`: the policy's call, plus, for the reference policies, the oracle's planning done for them)."""

    request_id: str
    answer: str
    action: Action | None
    parse_error: str | None
    random_action: bool
    latency_s: float
    policy_error: str | None = None  # the policy raised instead of answering (not a parse failure)


@dataclass
class EvalEpisode:
    task: str
    partition: str
    seed: int
    success: bool
    failure: str | None
    steps: list[StepRecord]
    episode: Episode  # the simulated episode: prompt, assets, observations, executed actions
    policy_seconds: float = 0.0
    unreachable: bool = False  # it ended because the policy's server could not be reached

    @property
    def policy_error(self) -> bool:
        return is_policy_error(self.failure)

    @property
    def answered(self) -> bool:
        """The policy answered at least one request of this episode."""
        return any(s.policy_error is None for s in self.steps)

    @property
    def parse_failures(self) -> int:
        return sum(s.parse_error is not None for s in self.steps)

    @property
    def budget_spent(self) -> bool:
        return self.failure == BUDGET_SPENT


def is_policy_error(failure: str | None) -> bool:
    return bool(failure) and failure.startswith(POLICY_ERROR + ":")


def random_action(task: str, partition: str, seed: int, step: int) -> Action:
    """LLaRA's fallback for an unreadable answer: pick and place anywhere in the workspace, any turn; drawn from
    a generator of (task, partition, seed, step), so a rerun executes the same one."""
    rng = np.random.default_rng([stable_hash("random-action"), stable_hash(task), stable_hash(partition), seed, step])
    pick = (float(rng.uniform(*X_BOUNDS)), float(rng.uniform(*Y_BOUNDS)))
    place = (float(rng.uniform(*X_BOUNDS)), float(rng.uniform(*Y_BOUNDS)))
    turn = int(rng.integers(-359, 360))
    return Action(pick, place, IDENTITY, yaw_quaternion(math.radians(-turn)))


@dataclass
class LiveView(View):
    """A front view of the running episode: the arrays themselves. PNG is lossless, so they are exactly what a
    recorded episode's bytes decode to; the loop skips the encode and decode (the record's row encodes them)."""

    rgb_image: np.ndarray | None = None
    segm_image: np.ndarray | None = None

    def segm_array(self) -> np.ndarray:
        return self.segm_image


def _view(obs) -> LiveView:
    return LiveView(None, None, obs.rgb_front, obs.segm_front)


class LiveEpisode:
    """The episode so far in the converters' record (front views), grown step by step."""

    def __init__(self, state: EpisodeState, task: str, partition: str, seed: int, perception: Perception):
        from vimagen.records import episode_id

        objects = [ObjectName(o.obj_id, o.shape, o.texture) for o in state.task.world.objects]
        assets = [AssetRecord(a.name, a.type, [ObjectName(o.obj_id, o.shape, o.texture) for o in a.objects],
                              _view(a.image)) for a in state.prompt_assets]
        self.record = EpisodeRecord(episode_id(task, partition, seed), task, partition, seed, state.prompt,
                                    state.task.end_effector, objects, [], assets, [])
        self.describer = Describer(self.record, perception)
        self.exact = self.describer if not perception.noise.active else \
            Describer(self.record, Perception(ExactDetector()))
        self.acts: list[str] = []  # the text of every executed action (the request's history)
        key = self.record.key
        # An ImageRef names its image by LLaRA's file path; these are the arrays behind those paths.
        self.images = {f"{key}/rgb_front/a_{a.name}.png": a.front.rgb_image for a in assets}

    def update(self, state: EpisodeState) -> EpisodeRecord:
        for obs in state.observations[len(self.record.frames):]:
            self.images[f"{self.record.key}/rgb_front/{len(self.record.frames)}.jpg"] = obs.rgb_front
            self.record.frames.append(_view(obs))
        return self.record


def evaluate_episode(world: World, task: str, partition: str, seed: int, policy: Policy,
                     options: EvalOptions) -> EvalEpisode:
    """Play one episode of (task, partition, seed) with `policy` answering the converters' requests."""
    perception = Perception(ExactDetector(), options.noise)
    uses_oracle = bool(getattr(policy, "uses_oracle", False))
    steps: list[StepRecord] = []
    live: list[LiveEpisode] = []
    stop: list[str] = []
    spent = [0.0]
    unreachable = [False]

    def act(state: EpisodeState) -> Action | None:
        if not live:
            live.append(LiveEpisode(state, task, partition, seed, perception))
        ep = live[0]
        record = ep.update(state)
        step = len(state.actions)
        built = step_request(record, options.format, step, ep.acts, ep.describer, options.image_order,
                             options.max_history, with_detections=True)
        t0 = time.perf_counter()  # the oracle's planning is the reference policies' own thinking: policy time
        hint = OracleHint(state.task.oracle(), ep.exact.detections(step)) if uses_oracle else None
        request = Request(f"{record.key}_{step}", options.format, task, partition, seed, step, built.human,
                          tuple(ep.images[image.path] for image in built.images),
                          tuple(image.role for image in built.images), built.detections, record.end_effector, hint,
                          tuple(a.name for a in record.assets if a.type == "scene"))
        try:
            answer = policy(request)
            if not isinstance(answer, str):
                answer = "" if answer is None else str(answer)
            answer.encode("utf-8")  # a lone surrogate cannot be recorded: this episode's failure, not the run's
        except (Exception, SystemExit) as err:  # noqa: BLE001 - a policy's own failure ends this episode, recorded
            spent[0] += time.perf_counter() - t0
            what = "its answer is not UTF-8 text" if isinstance(err, UnicodeEncodeError) else \
                f"{type(err).__name__}: {err}"
            reason = f"{POLICY_ERROR}: {what}".splitlines()[0][:300]
            steps.append(StepRecord(request.id, "", None, None, False, time.perf_counter() - t0, reason))
            stop.append(reason)
            unreachable[0] = isinstance(err, PolicyUnreachable)
            return None
        latency = time.perf_counter() - t0
        spent[0] += latency
        try:
            written = first_step(answer)
            action, error, fallback = written.to_action(), None, False
            # The history repeats the answer's own numbers, as the training history repeats the recorded answers.
            text = written_action_text(written.pick, written.place, written.rotation, record.end_effector)
        except AnswerError as err:
            error = str(err)
            if options.on_parse_error == "fail":
                steps.append(StepRecord(request.id, answer, None, error, False, latency))
                stop.append(f"parse failure at step {step + 1}: {error}")
                return None
            action, fallback = random_action(task, partition, seed, step), True
            text = action_text(action, None, record.end_effector)
        steps.append(StepRecord(request.id, answer, action, error, fallback, latency))
        ep.acts.append(text)
        return action

    full = options.record == "full"
    views, world.views = world.views, (VIEWS if full else ("front",))
    try:
        episode = run_episode(world, task, partition, seed, policy=act, max_steps=options.max_steps,
                              observe_last=full)
    finally:
        world.views = views
    failure = stop[0] if stop else episode.failure
    return EvalEpisode(task, partition, seed, episode.success, None if episode.success else failure, steps, episode,
                       spent[0], unreachable[0])
