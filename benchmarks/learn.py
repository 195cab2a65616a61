"""The whole learning loop in one command: generate, convert, build a model, train from scratch, evaluate, report.

    python benchmarks/learn.py                      # the CPU default (see LearnOptions below); resumable
    python benchmarks/learn.py --format litevlp-m --tasks long-horizon   # goal and history images, MOC on
    python benchmarks/learn.py --work lh --format litevlp-m --tasks long-horizon --init-from learn-work/run
                                                    # the same, fine-tuning the one-step policy (a backbone)
    python benchmarks/learn.py --device cuda --preset base --episodes-per-task 4000 --train-minutes 60

Every stage is a vimagen / litevlp-train command, printed before it runs, so the loop is reproducible by hand;
each resumes (the same command again continues where it stopped), so the script may be stopped and started again
with the same --work. What it prints at the end:
- per-task closed-loop success (L1, or each of --eval-partitions; seeds from --first-seed, `vimagen eval`) of the
  untrained model and the trained one, with n and Wilson 95 % intervals, and the share of first answers that parse;
- the learning curve: the figures logged during training (held-out answer-token and coordinate-digit accuracy,
  closed-loop success on a few episodes, the first pick's distance to the asked object and its spread);
- the time split over the stages.
The report is also written to WORK/report.md and WORK/report.json; `benchmarks/arms.py` prints several runs (the
arms of a comparison) side by side.
"""

from __future__ import annotations

import argparse
import ast
import inspect
import itertools
import json
import shlex
import subprocess
import sys
import textwrap
import time
import typing
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import IO

from converters.auxiliary import AUX_SETS, SCENE_LOC
from converters.convert import ConvertError, ConvertOptions
from converters.formats import ANSWER_MODES
from converters.retries import RETRY_COUNTS, RETRY_SETS
from litevlp_train.tiny import TOKENIZER_STYLES
from vimagen.evaluation.summary import wilson  # Wilson 95 % interval, percent
from vimagen.sim.partitions import PARTITIONS

FORMATS = ("d-inbc", "litevlp-m")  # the request formats the loop trains: one image, or goal and history images
ONE_STEP_TASKS = ("visual_manipulation", "rotate", "scene_understanding", "novel_noun")
# Named task lists --tasks takes: the L1 tasks of VIMA's long-horizon groups (goal reaching: rearrange,
# rearrange_then_restore; reasoning: same_shape, manipulate_old_neighbor; constraints: sweep_without_exceeding;
# one-shot imitation: follow_order, pick_in_order_then_restore), LiteVLP's memory claim.
TASK_GROUPS = {
    "long-horizon": ("rearrange", "rearrange_then_restore", "follow_order", "same_shape", "manipulate_old_neighbor",
                     "pick_in_order_then_restore", "sweep_without_exceeding"),
}
AUX_B_SETS = ("obj_loc", "obj_det", "act_pred", "fut_pred")
SCENE_LOC_SETS = AUX_SETS[SCENE_LOC]  # vimagen's own auxiliary set (converters.auxiliary): a box read from the text
MODEL_SIZE_OPTIONS = ("hidden", "layers", "heads", "image_size", "downsample_ratio")  # make-model's, by LearnOptions field
HELD_OUT_SEED = 100_000  # train-partition seeds far from the training blocks (0 ...)


@dataclass(frozen=True)
class LearnOptions:
    """The loop's options, each the command-line option of its name (`episodes_per_task`: --episodes-per-task;
    a bool also has its --no- form). The defaults are the CPU default, chosen by measurement on the 2-core machine
    (the runs are in the closing note of the learning-loop issue)."""

    work: Path = Path("learn-work")
    """Working directory (resumable)."""
    format: str = field(default="d-inbc", metadata={"choices": FORMATS})
    """Request format: d-inbc (one image a request) or litevlp-m (goal images, history and current observation)."""
    tasks: str = ",".join(ONE_STEP_TASKS)
    """Comma list of tasks, or the name of a list: long-horizon (the seven L1 tasks of VIMA's long-horizon
    groups)."""
    episodes_per_task: int = 1000
    """Episodes generated per task for training."""
    sets: str | None = None
    """Sets trained on: the format's set (d-inbc or litevlp-m) plus any of aux-b's obj_loc, obj_det, act_pred,
    fut_pred and scene_loc (`vimagen convert --format scene-loc`: an object's box read from the observations'
    detection text, no image) (default: the format's set and obj_loc)."""
    mix: bool = False
    """LLaRA's 1:1 mix: each auxiliary set capped at the D-inBC count (`vimagen convert --mix`), instead of all of
    aux-b's samples beside D-inBC."""
    group_by_length: bool | None = None
    """Batches of samples of like length (the Trainer's group_by_length): less padding per step (default: on for
    litevlp-m, whose requests are 4-12x as long as the one-image obj_loc samples beside them, so that a random batch
    costs its one long request; off for d-inbc, where it learned less per step)."""
    retry_samples: bool = True
    """Add the format's retry samples (`vimagen convert --retry-samples`: the request after a missed pick, answered
    with the episode's own action) and train on their set, d-inbc-retry or litevlp-m-retry (--no-retry-samples:
    the format's set alone)."""
    retry_misses: int = 4
    """Retry samples with 1 .. this many misses in the history (`vimagen convert --retry-misses`)."""
    retry_counts: str = field(default="one", metadata={"choices": RETRY_COUNTS})
    """With --retry-misses N: a retry sample per action for each count 1 .. N (each), or one with its count drawn
    from 1 .. N (one: as many retry samples as with one miss; `vimagen convert --retry-counts`)."""
    answer: str = field(default="multi", metadata={"choices": ANSWER_MODES})
    """The answers trained on (`vimagen convert --answer`): every remaining action (LLaRA's default) or the next
    one, the only one the closed loop executes."""
    max_history: int | None = None
    """litevlp-m: at most this many earlier observations as images (`vimagen convert --max-history`; default: the
    converter's, 4). The evaluations ask as the checkpoint was trained."""
    moc: bool | None = None
    """Multi-observation compression (default: on for litevlp-m, off for d-inbc's one image)."""
    init_from: Path | None = None
    """Start from this trained checkpoint (another run's WORK/run: its weights and tokenizer) instead of a random
    model of --preset; the start is evaluated where the untrained model is (WORK/eval-untrained), asked in this
    run's format. A backbone, as LiteVLP starts from InternVL: the size options do not go with it."""
    preset: str = "small"
    """make-model preset (tiny, small, base, large)."""
    tokenizer: str = field(default="phrases", metadata={"choices": TOKENIZER_STYLES})
    """make-model's tokenizer style (words: one token per word wherever it stands)."""
    hidden: int | None = None
    """make-model's hidden size (default: the preset's)."""
    layers: int | None = None
    """make-model's layers (default: the preset's)."""
    heads: int | None = None
    """make-model's attention heads (default: the preset's)."""
    image_size: int | None = None
    """make-model's image side in pixels, a multiple of 28 (default: the preset's)."""
    downsample_ratio: float | None = None
    """make-model's pixel shuffle (0.5, or 1.0: 4x the tokens)."""
    grounding_weight: float = 1.0
    """Weight of the image-token grounding loss (litevlp_train.grounding); 0: off."""
    batch: int = 8
    """Samples per training step."""
    lr: float = 1.5e-3
    """Peak learning rate."""
    warmup: float = 0.03
    """Warm-up: a ratio of the training steps below 1, else steps."""
    max_steps: int = 32000
    """Training steps at most."""
    train_minutes: float = 112.0
    """Training stops at this wall-clock budget even before --max-steps."""
    fit_schedule: bool = False
    """End the learning-rate schedule at the step the --train-minutes budget is projected to end at, where that
    comes before --max-steps (`litevlp-train train --fit_schedule_to_budget`): the cosine decays in full however fast
    the machine is."""
    eval_every: int = 2500
    """Measure every N training steps (held-out and closed-loop figures)."""
    loop_episodes: int = 2
    """Closed-loop episodes per task at each measurement during training."""
    eval_episodes: int = 20
    """Closed-loop episodes per task of the final evaluations (untrained and trained)."""
    first_seed: int = 200_000
    """First seed of the final evaluations (in each partition)."""
    eval_partitions: str = "L1"
    """Comma list of the partitions of the final evaluations (L1, L2, L3, L4): L1's are eval-untrained and
    eval-trained, another's eval-untrained-L2 and so on; the report has a table per partition."""
    max_tokens: int = 192
    """Longest answer generated in closed loop (an untrained model writes to the limit)."""
    image_cache_mb: float = 0.0
    """Keep the processed tiles of up to this many MB of images in memory while training (`litevlp-train train
    --image_cache_mb`: each frame decoded and processed once; benchmarks/train_step.py); 0: off."""
    device: str = field(default="cpu", metadata={"choices": ("cpu", "cuda")})
    """Where the model trains and runs."""
    workers: int = 2
    """Processes of generation, conversion and CPU evaluation."""
    seed: int = 0
    """Seed of the model's weights and of the training order."""

    @property
    def task_names(self) -> tuple[str, ...]:
        return TASK_GROUPS.get(self.tasks) or tuple(t for t in self.tasks.split(",") if t)

    @property
    def partitions(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(p.strip() for p in self.eval_partitions.split(",") if p.strip()))

    @property
    def task_list(self) -> str:
        return ",".join(self.task_names)

    @property
    def aux_sets(self) -> list[str]:
        return [s for s in (self.sets or "").split(",") if s and s != self.format]

    @property
    def needs_aux_b(self) -> bool:
        # aux-b's sets, or the grounding loss, whose targets come from aux-b's obj_det boxes
        return bool(set(self.aux_sets) - set(SCENE_LOC_SETS) or self.grounding_weight)

    @property
    def mixed(self) -> bool:
        return self.mix and self.needs_aux_b  # aux-b --mix then holds the D-inBC samples

    @property
    def main_set(self) -> str:
        """The main conversion's directory: the format's set, or its retry set when it holds retry samples."""
        return RETRY_SETS[self.format] if self.retry_samples else self.format

    @property
    def train_sets(self) -> list[str]:
        return [s for s in self.sets.split(",") if s] + ([RETRY_SETS[self.format]] if self.retry_samples else [])

    @property
    def layout_args(self) -> list[str]:
        """litevlp-m's layout option of `vimagen convert` and `vimagen eval`, where given."""
        return [] if self.max_history is None else ["--max-history", str(self.max_history)]

    @property
    def layout_phrases(self) -> list[str]:
        """The request layout where it is not the default, in a report's words ("history 0", "single answers")."""
        return ([] if self.max_history is None else [f"history {self.max_history}"]) + \
            ([] if self.answer == "multi" else [f"{self.answer} answers"])

    @property
    def retry_options(self) -> dict:
        """The main conversion's retry options as ConvertOptions takes them, each only where it applies (no count
        drawn with one miss): the one source of learn.py's check, `vimagen convert`'s arguments and the report."""
        if not self.retry_samples:
            return {}
        several = self.retry_misses > 1
        return {"retries": True, "retry_misses": self.retry_misses if several else None,
                "retry_counts": self.retry_counts if several and self.retry_counts != "each" else None}

    @property
    def retry_args(self) -> list[str]:
        """`vimagen convert`'s retry arguments of the main conversion (retry_options as text)."""
        r = self.retry_options
        args = ["--retry-samples"] if r else []
        args += ["--retry-misses", str(r["retry_misses"])] if r.get("retry_misses") else []
        return args + (["--retry-counts", r["retry_counts"]] if r.get("retry_counts") else [])

    @property
    def answer_args(self) -> list[str]:
        """The main conversions' --answer, where not the default."""
        return [] if self.answer == "multi" else ["--answer", self.answer]

    @property
    def uses_moc(self) -> bool:
        return self.format == "litevlp-m" if self.moc is None else self.moc

    @property
    def grouped(self) -> bool:
        """Batches of like length (--group-by-length, or the format's default)."""
        return self.format == "litevlp-m" if self.group_by_length is None else self.group_by_length

    def resolved(self) -> LearnOptions:
        """Checked options with the defaults that depend on others filled in; exits in one line when they do not go
        together (before anything is run)."""
        sets = self.sets or f"{self.format},obj_loc"
        names = [s for s in sets.split(",") if s]
        unknown = set(names) - {self.format, *AUX_B_SETS, *SCENE_LOC_SETS}
        if self.format not in names or unknown:
            sys.exit(f"learn: --sets must hold {self.format} and only aux-b's {', '.join(AUX_B_SETS)} or "
                     f"{', '.join(SCENE_LOC_SETS)} (got {sets})")
        if self.mix and set(names) & set(SCENE_LOC_SETS):
            sys.exit(f"learn: --mix is LLaRA's aux-b mix; {', '.join(SCENE_LOC_SETS)} is not part of it")
        if self.mix and self.format != "d-inbc":
            sys.exit(f"learn: --mix is LLaRA's D-inBC mix; it does not go with --format {self.format}")
        if self.mix and self.needs_aux_b and self.retry_samples:
            sys.exit("learn: retry samples (on by default) and --mix do not go together: the mix's D-inBC samples "
                     "have no retries; add --no-retry-samples to train on the mix")
        if self.retry_misses < 1:
            sys.exit(f"learn: --retry-misses must be >= 1 (got {self.retry_misses})")
        if self.max_steps < 1 or self.train_minutes <= 0:  # the trainer's own check would come after 5 minutes of work
            sys.exit(f"learn: --max-steps must be >= 1 and --train-minutes > 0 (got {self.max_steps} and "
                     f"{self.train_minutes:g})")
        try:  # the main conversion's own check of --answer, --max-history and the retry options, before anything runs
            ConvertOptions(self.format, self.answer, max_history=self.max_history, **self.retry_options).resolved()
        except ConvertError as err:
            sys.exit(f"learn: {err}")
        if not self.task_names:
            sys.exit("learn: --tasks names no task")
        if self.init_from is not None:
            sizes = [f"--{k.replace('_', '-')}" for k in MODEL_SIZE_OPTIONS if getattr(self, k) is not None]
            if sizes:
                sys.exit(f"learn: {', '.join(sizes)} do not go with --init-from: the checkpoint has its own size")
            start, work = self.init_from.resolve(), self.work.resolve()
            if start == work or work in start.parents:
                sys.exit(f"learn: --init-from {self.init_from} lies inside --work {self.work}, which this run writes; "
                         "give another run's checkpoint")
            if not (self.init_from / "config.json").is_file():
                sys.exit(f"learn: --init-from {self.init_from} is not a checkpoint (no config.json); give a trained "
                         "run's directory, e.g. another learn.py --work's run")
        bad = [p for p in self.partitions if p not in PARTITIONS[1:]]
        if bad or not self.partitions:
            sys.exit(f"learn: --eval-partitions must be a comma list of {', '.join(PARTITIONS[1:])} (got "
                     f"{self.eval_partitions!r}{': ' + ', '.join(bad) if bad else ''})")
        return replace(self, sets=sets)


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass (the string that follows the field in the class body)."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    return {a.target.id: " ".join(b.value.value.split()) for a, b in itertools.pairwise(body)
            if isinstance(a, ast.AnnAssign) and isinstance(b, ast.Expr) and isinstance(b.value, ast.Constant)}


def parse_options(argv: list[str] | None = None) -> LearnOptions:
    """LearnOptions from the command line: one option per field, its help the field's docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    docs, hints = field_docs(LearnOptions), typing.get_type_hints(LearnOptions)
    for f in fields(LearnOptions):
        kind = next(t for t in typing.get_args(hints[f.name]) or (hints[f.name],) if t is not type(None))
        extra = {"action": argparse.BooleanOptionalAction} if kind is bool else {"type": kind}
        p.add_argument("--" + f.name.replace("_", "-"), default=f.default, help=docs[f.name], **extra, **f.metadata)
    return LearnOptions(**vars(p.parse_args(argv))).resolved()


Runner = Callable[[list[str], IO[str]], int]


def run_process(argv: list[str], log: IO[str]) -> int:
    """A stage's command as a process of its own, its output into the log; returns its exit status."""
    return subprocess.run(argv, stdout=log, stderr=subprocess.STDOUT, check=False).returncode


class Stages:
    """Runs the loop's commands, each printed and timed; `runner` runs one (its own process, by default)."""

    def __init__(self, log: Path, runner: Runner = run_process):
        self.times: dict[str, float] = {}
        self.log = log
        self.runner = runner

    def run(self, name: str, argv: list[str]) -> None:
        line = " ".join(shlex.quote(a) for a in argv)
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {line}", flush=True)
        t0 = time.perf_counter()
        with self.log.open("a") as log:
            log.write(f"\n$ {line}\n")
            log.flush()
            code = self.runner(argv, log)
        self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t0
        if code:
            tail = self.log.read_text().splitlines()[-5:]
            sys.exit(f"learn: {name} failed (exit {code}); see {self.log}:\n" + "\n".join(tail))


def eval_figures(out: Path) -> dict:
    """Per task: episodes, successes and first answers that parse, read from an eval's shards."""
    import pyarrow.parquet as pq

    tasks: dict[str, dict] = {}
    for shard in sorted(out.glob("*.parquet")):
        for row in pq.read_table(shard, columns=["task", "success", "step_records"]).to_pylist():
            t = tasks.setdefault(row["task"], {"n": 0, "success": 0, "first_parsed": 0})
            t["n"] += 1
            t["success"] += bool(row["success"])
            steps = row["step_records"] or []
            t["first_parsed"] += bool(steps) and steps[0]["parse_error"] is None
    return tasks


def _states(run: Path) -> list[Path]:
    """trainer_state.json of the final model, then of the checkpoints from the newest: those that exist."""
    states = [run / "trainer_state.json"] + sorted(run.glob("checkpoint-*/trainer_state.json"),
                                                   key=lambda p: -int(p.parent.name.split("-")[-1]))
    return [s for s in states if s.exists()]


def trained_seconds(run: Path) -> float | None:
    """The training clock of the time budget (litevlp_train.callbacks.TimeBudget) at the newest saved state: every
    invocation's training together, where the time split counts only this one's."""
    from litevlp_train.callbacks import TimeBudget

    for state in _states(run):
        if (spent := TimeBudget.spent_in(json.loads(state.read_text()).get("stateful_callbacks", {}))) is not None:
            return spent
    return None


def curve(run: Path) -> list[dict]:
    """The eval_* entries of the run's log history (trainer_state.json of the final model or last checkpoint)."""
    states = _states(run)
    if not states:
        return []
    history = json.loads(states[0].read_text())["log_history"]
    loss = {h["step"]: h["loss"] for h in history if "loss" in h}
    rows = [h for h in history if any(k.startswith("eval_") for k in h)]
    for r in rows:
        r["train_loss"] = loss.get(r["step"], loss.get(max((s for s in loss if s <= r["step"]), default=0)))
    return rows


def eval_dir(work: Path, which: str, partition: str) -> Path:
    """The final evaluation of the untrained or trained model on a partition: WORK/eval-trained for L1 (as the loop
    has always written it), WORK/eval-trained-L2 for L2."""
    return work / (f"eval-{which}" + ("" if partition == "L1" else f"-{partition}"))


def success_table(o: LearnOptions, partition: str, before: dict, after: dict) -> list[str]:
    """The per-task closed-loop table of one partition: untrained and trained success, the Wilson interval, the
    first answers that parse, and the mean over the tasks."""
    lines = [f"Closed loop: {partition}, {o.eval_episodes} episodes per task, seeds {o.first_seed}.. "
             "(success %, Wilson 95 % interval; first answers that parse).", "",
             f"| task | {'start' if o.init_from else 'untrained'} | trained | 95 % CI | first answers parsed |",
             "|---|---|---|---|---|"]
    tot = {"n": 0, "success": 0, "first_parsed": 0}
    rates = []
    for task in o.task_names:
        b, a = before.get(task, {"n": 0, "success": 0}), after.get(task, {"n": 0, "success": 0, "first_parsed": 0})
        lo, hi = wilson(a["success"], a["n"])
        rate = 100 * a["success"] / max(a["n"], 1)
        rates.append(rate)
        lines.append(f"| {task} | {100 * b['success'] / max(b['n'], 1):.1f} (n={b['n']}) | {rate:.1f} (n={a['n']}) | "
                     f"{lo:.1f}-{hi:.1f} | {a['first_parsed']}/{a['n']} |")
        for k in tot:
            tot[k] += a.get(k, 0)
    lo, hi = wilson(tot["success"], tot["n"])
    b_tot = sum(v["success"] for v in before.values()), sum(v["n"] for v in before.values())
    lines.append(f"| **mean** | {100 * b_tot[0] / max(b_tot[1], 1):.1f} (n={b_tot[1]}) | "
                 f"**{sum(rates) / max(len(rates), 1):.1f}** (n={tot['n']}) | {lo:.1f}-{hi:.1f} | "
                 f"{tot['first_parsed']}/{tot['n']} ({100 * tot['first_parsed'] / max(tot['n'], 1):.0f} %) |")
    return lines + [""]


def final_figures(o: LearnOptions, work: Path) -> dict[str, dict[str, dict]]:
    """Per partition, the untrained and the trained model's figures (eval_figures of their eval_dir)."""
    return {p: {w: eval_figures(eval_dir(work, w, p)) for w in ("untrained", "trained")} for p in o.partitions}


def report(o: LearnOptions, stages: Stages, work: Path, figures: dict[str, dict[str, dict]]) -> str:
    layout = "" if o.format == "d-inbc" and not o.uses_moc else f"{o.format}, MOC {'on' if o.uses_moc else 'off'}, "
    layout += "".join(f"{phrase}, " for phrase in o.layout_phrases)
    retry = o.retry_options
    drawn = ", one count drawn per action" if retry.get("retry_counts") == "one" else ""
    misses = f" (1-{retry['retry_misses']} misses{drawn})" if retry.get("retry_misses") else ""
    start = o.preset if o.init_from is None else f"from {o.init_from}"
    lines = [f"# Learning loop ({layout}{start}, {o.episodes_per_task} episodes per task, sets {o.sets}"
             f"{' (1:1 mix)' if o.mix else ''}{', retry samples' + misses if o.retry_samples else ''}"
             f"{', grouped by length' if o.grouped else ''}, "
             f"batch {o.batch}, lr {o.lr}, grounding weight {o.grounding_weight}, seed {o.seed}, "
             f"device {o.device})", ""]
    if o.tasks in TASK_GROUPS:
        lines += [f"Tasks: {o.tasks} = {', '.join(o.task_names)}.", ""]
    for partition in o.partitions:
        lines += success_table(o, partition, figures[partition]["untrained"], figures[partition]["trained"])
    lines += ["Learning curve (logged during training; held-out teacher-forced figures, and closed-loop figures on "
              f"{o.loop_episodes} episodes per task of seeds {o.first_seed + 10_000}..):", "",
              "| step | train loss | held-out loss | token acc | coord-digit loss | coord-digit acc | success | "
              "pick dist (m) | picks within 4 cm | pick spread (m) |", "|---|---|---|---|---|---|---|---|---|---|"]

    def f(v, fmt="{:.3f}"):
        return "" if v is None else fmt.format(v)

    for r in curve(work / "run"):
        lines.append(f"| {r['step']} | {f(r.get('train_loss'))} | {f(r.get('eval_loss'))} | "
                     f"{f(r.get('eval_token_accuracy'))} | {f(r.get('eval_coord_loss'))} | "
                     f"{f(r.get('eval_coord_accuracy'))} | {f(r.get('eval_success'), '{:.2f}')} | "
                     f"{f(r.get('eval_pick_distance'))} | {f(r.get('eval_pick_near'), '{:.2f}')} | "
                     f"{f(r.get('eval_pick_spread'))} |")
    total = sum(stages.times.values())
    lines += ["", "Time split (this invocation; a resumed stage counts only what it did now):", "",
              "| stage | seconds | share |", "|---|---|---|"]
    lines += [f"| {k} | {v:.0f} | {100 * v / max(total, 1e-9):.0f} % |" for k, v in stages.times.items()]
    lines.append(f"| total | {total:.0f} | |")
    if (spent := trained_seconds(work / "run")) is not None:
        lines += ["", "Training clock over every invocation (the time budget's count, resumes included): "
                  f"{spent:.0f} s ({spent / 60:.1f} min of {o.train_minutes:g})."]
    return "\n".join(lines) + "\n"


def generate(stages: Stages, o: LearnOptions, work: Path) -> None:
    """The training episodes, and ten episodes per task of far seeds for the held-out figures."""
    n_tasks = len(o.task_names)
    stages.run("generate", ["vimagen", "generate", "--tasks", o.task_list, "--n", str(o.episodes_per_task * n_tasks),
                            "--out", str(work / "episodes"), "--workers", str(o.workers)])
    stages.run("generate", ["vimagen", "generate", "--tasks", o.task_list, "--n", str(10 * n_tasks), "--seed",
                            str(HELD_OUT_SEED), "--out", str(work / "held-out-episodes"), "--workers", "1"])


def convert(stages: Stages, o: LearnOptions, work: Path) -> list[Path]:
    """The conversions trained on (the format's set, with its retry samples, and aux-b or aux-b's mix) and the
    held-out one; returns the directories trained on."""
    main_set = work / o.main_set
    fmt = ["--format", o.format, *o.layout_args, *o.answer_args]
    if not o.mixed:
        stages.run("convert", ["vimagen", "convert", str(work / "episodes"), *fmt, "--out", str(main_set),
                               "--workers", str(o.workers), *o.retry_args])
    stages.run("convert", ["vimagen", "convert", str(work / "held-out-episodes"), *fmt, "--out",
                           str(work / "held-out"), "--workers", "1"])
    data = [main_set]
    if o.needs_aux_b:
        data = [work / "aux-b-mix"] if o.mixed else data + [work / "aux-b"]
        mix = ["--mix", *o.answer_args] if o.mixed else []  # the mix's D-inBC samples answer as the main set's would
        stages.run("convert", ["vimagen", "convert", str(work / "episodes"), "--format", "aux-b", "--out",
                               str(data[-1]), "--workers", str(o.workers), *mix])
    if set(o.aux_sets) & set(SCENE_LOC_SETS):
        data.append(work / SCENE_LOC)
        stages.run("convert", ["vimagen", "convert", str(work / "episodes"), "--format", SCENE_LOC, "--out",
                               str(data[-1]), "--workers", str(o.workers)])
    return data


def make_model(stages: Stages, o: LearnOptions, work: Path, data: list[Path]) -> Path:
    """The model training starts from: --init-from's checkpoint, or the untrained model (its tokenizer learned from
    the data), made unless it exists."""
    if o.init_from is not None:
        return o.init_from.resolve()
    model = work / "model"
    if not (model / "config.json").exists():
        size = [f"--{k.replace('_', '-')}={v}" for k in MODEL_SIZE_OPTIONS if (v := getattr(o, k)) is not None]
        vocab = [a for d in data for a in ("--vocab-from", str(d))]
        stages.run("make-model", ["litevlp-train", "make-model", str(model), "--preset", o.preset, *size, *vocab,
                                  "--tokenizer", o.tokenizer, "--seed", str(o.seed)])
    return model


def evaluate(stages: Stages, o: LearnOptions, which: str, checkpoint: Path, work: Path) -> None:
    """`vimagen eval` of the untrained or trained checkpoint on each of --eval-partitions, into eval_dir (requests
    in the loop's format; d-inbc is eval's default)."""
    for partition in o.partitions:
        evaluate_on(stages, o, f"eval {which}" + ("" if partition == "L1" else f" {partition}"), checkpoint,
                    partition, eval_dir(work, which, partition))


def evaluate_on(stages: Stages, o: LearnOptions, name: str, checkpoint: Path, partition: str, out: Path) -> None:
    fmt = [] if o.format == "d-inbc" else ["--format", o.format, *o.layout_args]
    if o.init_from is not None and checkpoint == o.init_from.resolve():
        fmt += ["--force-format"]  # the start may have learned another format; it is asked in this run's
    stages.run(name, ["vimagen", "eval", "--policy", f"litevlp:{checkpoint}", "--partitions", partition, "--tasks",
                      o.task_list, *fmt, "--episodes", str(o.eval_episodes), "--first-seed", str(o.first_seed),
                      "--max-tokens", str(o.max_tokens), "--workers", "1" if o.device == "cuda" else str(o.workers),
                      "--out", str(out)])


def trainer_options(o: LearnOptions, work: Path) -> list[str]:
    """The `litevlp-train train` options after the data, model, output and MOC: the sets, the schedule, the
    evaluation during training and the device (benchmarks/train_step.py times steps with these)."""
    argv = ["--sets", *o.train_sets, "--freeze_vision", "False",
            "--max_steps", str(o.max_steps), "--time_budget_minutes", str(o.train_minutes),
            "--per_device_train_batch_size", str(o.batch), "--learning_rate", str(o.lr),
            "--warmup_steps", str(o.warmup), "--weight_decay", "0.01",
            "--grounding_weight", str(o.grounding_weight), "--logging_steps", "50",
            "--save_steps", "500", "--save_total_limit", "2", "--seed", str(o.seed),
            "--eval_every", str(o.eval_every), "--held_out", str(work / "held-out"),
            "--eval_tasks", o.task_list, "--eval_episodes", str(o.loop_episodes),
            "--eval_first_seed", str(o.first_seed + 10_000), "--dataloader_num_workers", "0"]
    if o.format != "d-inbc":  # the trainer's closed loop asks in d-inbc unless told
        argv += ["--eval_format", o.format]
    argv += ["--bf16", "True"] if o.device == "cuda" else ["--use_cpu", "True"]
    if o.grouped:
        argv += ["--train_sampling_strategy", "group_by_length"]
    if o.image_cache_mb:
        argv += ["--image_cache_mb", str(o.image_cache_mb)]
    if o.fit_schedule:
        argv += ["--fit_schedule_to_budget", "True"]
    return argv


def train(stages: Stages, o: LearnOptions, work: Path, data: list[Path], model: Path) -> Path:
    """Training from scratch into WORK/run, unless its final model exists."""
    run = work / "run"
    if not (run / "model.safetensors").exists():
        stages.run("train", ["litevlp-train", "train", *[a for d in data for a in ("--data", str(d))], "--model",
                             str(model), "--out", str(run), "--moc" if o.uses_moc else "--no-moc",
                             *trainer_options(o, work)])
    return run


def write_report(o: LearnOptions, stages: Stages, work: Path, run: Path) -> str:
    """WORK/report.md and WORK/report.json; returns the report's text."""
    figures = final_figures(o, work)
    text = report(o, stages, work, figures)
    l1 = figures.get("L1") or {w: eval_figures(eval_dir(work, w, "L1")) for w in ("untrained", "trained")}
    (work / "report.md").write_text(text)
    (work / "report.json").write_text(json.dumps({"args": {k: str(v) for k, v in asdict(o).items()},
                                                  **l1,
                                                  "partitions": figures,
                                                  "curve": curve(run), "seconds": stages.times}, indent=2))
    return text


def main(argv: list[str] | None = None, runner: Runner = run_process) -> None:
    """The loop: each step runs its commands through `runner` (the tests run them in their own process)."""
    options = parse_options(argv)  # every option checked before anything is run
    work = options.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    stages = Stages(work / "learn.log", runner)
    generate(stages, options, work)
    data = convert(stages, options, work)
    model = make_model(stages, options, work, data)
    evaluate(stages, options, "untrained", model, work)
    run = train(stages, options, work, data, model)
    evaluate(stages, options, "trained", run, work)
    print(write_report(options, stages, work, run))


if __name__ == "__main__":
    main()
