"""The `vimagen eval`, `sweep`, `compare-sweeps` and `first-actions` commands (registered on the `vimagen` app in
vimagen/cli.py)."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

PARTITIONS_HELP = "Comma list of partitions (L1, L2, L3, L4; train also works)."
FORMAT_HELP = ("Request format: d-inbc, inbc, litevlp-s, litevlp-m (default: what a litevlp: checkpoint was "
               "trained on, else d-inbc).")
FORCE_HELP = "Evaluate with a --format / --image-order / --max-history other than the checkpoint was trained on."
MAX_RETRIES = 10  # openai_chat.MAX_RETRIES (not imported here: `--help` stays fast)
BACKEND_HELP = "local (worker processes) or ray (Ray tasks, one unit of seeds each; the ray extra)."
RAY_ADDRESS_HELP = "Ray cluster to run on, host:port or ray://host:port (default: start a local Ray)."
POLICY_HELP = ("oracle, detector-oracle, openai:URL (an OpenAI-compatible server, with --model), "
               "litevlp:CHECKPOINT, or package.module:callable (your own `fn(request) -> str`).")


# The options eval and sweep share, declared once (typer reads the Option from the annotation).
Policy = Annotated[str, typer.Option("--policy", help=POLICY_HELP)]
Partitions = Annotated[str, typer.Option(help=PARTITIONS_HELP)]
Tasks = Annotated[str, typer.Option(help="Comma list of tasks to evaluate (default: each partition's list).")]
Out = Annotated[Path, typer.Option("--out", help="Output directory; the same command again resumes it.")]
OnParseError = Annotated[str, typer.Option(help="fail (the episode fails, recorded) or random (LLaRA's random "
                                                "action; still counted).")]
Format = Annotated[str, typer.Option("--format", help=FORMAT_HELP)]
NoiseOn = Annotated[str, typer.Option(help="Which descriptions the noise degrades.")]
Model = Annotated[str, typer.Option(help="openai: the served model's name (default: the server's first).")]
MaxSteps = Annotated[int, typer.Option(help="At most this many actions per episode (LLaRA: 8).")]
Workers = Annotated[int, typer.Option(help="Processes, each with its own policy and world; with --backend ray, the "
                                           "CPUs of the local Ray it starts.")]
Backend = Annotated[str, typer.Option(help=BACKEND_HELP)]
RayAddress = Annotated[str, typer.Option(help=RAY_ADDRESS_HELP)]
Seed = Annotated[int, typer.Option(help="Seed handed to the policy factory (for policies that sample).")]
Timeout = Annotated[float, typer.Option(help="Seconds per request (openai: per try, then retried; module:callable: "
                                             "then that episode's policy error).")]
Retries = Annotated[int, typer.Option(help=f"openai: retries of a failed request (at most {MAX_RETRIES}).")]
MaxTokens = Annotated[int, typer.Option(help="openai / litevlp: at most this many answer tokens (default 256 / 384).")]
SystemPrompt = Annotated[str, typer.Option(help="openai: a system message sent before every request (default: none, "
                                                "as LLaRA and LiteVLP train).")]
ApiKey = Annotated[str, typer.Option(envvar="OPENAI_API_KEY", show_envvar=True,
                                     help="openai: the server's API key (default: $OPENAI_API_KEY, else none).")]
ForceFormat = Annotated[bool, typer.Option("--force-format", help=FORCE_HELP)]
Record = Annotated[str, typer.Option(help="What each episode's record holds: policy (the front views the policy was "
                                          "shown, the cheap default) or full (both views of every observation, the "
                                          "scene after the last action included, as generate records).")]
DEFAULT_WORKERS = min(2, os.cpu_count() or 1)


def _fail(message: str, code: int = 2) -> None:
    from vimagen.cliutil import fail

    fail(message, code)


def _split(spec: str, option: str = "--tasks") -> tuple[str, ...] | None:
    """A comma list option; "all" is None (every task). Raises UsageError for an empty list or item."""
    from vimagen.cliutil import comma_list

    return None if spec.strip() == "all" else comma_list(spec, option)


def _request_options(policy: str, format, image_order, max_history, force: bool) -> dict:
    """--format, --image-order, --max-history as given, else as the policy's checkpoint was trained (said on the
    console), else the defaults; a given one that differs from the training is refused unless --force-format."""
    from vimagen.cliutil import console
    from vimagen.evaluation.policies import PolicyError, resolve_request_options

    given = {"format": format, "image_order": image_order, "max_history": max_history}
    try:
        options, note = resolve_request_options(policy, given, force)
    except PolicyError as err:
        _fail(str(err))
    if note:
        console.print(note, highlight=False, soft_wrap=True)
    return options


def _checked(config: dict, factory: dict, workers: int, backend: str, ray_address: str | None):
    """The options eval and sweep share, checked before any output: the EvalConfig (the noise parsed here, once),
    the policy factory's options and the worker count. A bad one is a one-line error (exit 2)."""
    from detectors import NoiseError, parse_noise
    from vimagen.cliutil import UsageError, check_workers
    from vimagen.evaluation.policies import PolicyError
    from vimagen.evaluation.run import EvalConfig, EvalError
    from vimagen.generation.backends import check_backend

    try:
        noise = parse_noise(config.pop("noise"), config.pop("noise_on"))
        config = EvalConfig(partitions=_split(config.pop("partitions"), "--partitions"),
                            tasks=_split(config.pop("tasks")), noise=noise, **config)
        options = _policy_options(**factory)
        workers = check_workers(workers)
        check_backend(backend, workers, ray_address)
    except (EvalError, NoiseError, PolicyError, UsageError, ValueError) as err:
        _fail(str(err))
    return config, options, workers


def _policy_options(model, seed, timeout, retries, api_key) -> dict:
    """What the policy factory gets besides the spec; --timeout and --retries are checked here, before any output."""
    from vimagen.evaluation.policies.openai_chat import check_limits

    check_limits(timeout, retries)
    return {"model": model, "seed": seed, "timeout": timeout, "retries": retries, "api_key": api_key}


class _Progress:
    """Progress over episodes, advanced as each one finishes: a rich bar on a terminal; in a log (SLURM, nohup, a
    pipe), where the bar would stay silent, a plain line every PLAIN_SECONDS: episodes done, success so far, rate
    and time left."""

    def __init__(self, label: str):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        from vimagen.cliutil import console

        self.label, self.console, self.plain = label, console, not console.is_terminal
        self.progress = None if self.plain else Progress(
            TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[ok]}"),
            TimeRemainingColumn(), console=console, transient=True)
        self.task = None
        self.total = self.done = self.ran = self.successes = 0
        self.t0 = self.printed = 0.0

    def start(self, total: int, done: int) -> None:
        import time

        self.total, self.done, self.t0 = total, done, time.perf_counter()
        self.printed = self.t0
        if self.progress is not None:
            self.progress.start()
            self.task = self.progress.add_task("eval", total=total, completed=done, ok="")

    def episode(self, success: bool) -> None:
        import time

        from vimagen.generation.progress import PLAIN_SECONDS, duration

        self.done, self.ran, self.successes = self.done + 1, self.ran + 1, self.successes + bool(success)
        ok = f"{self.successes}/{self.ran} succeeded this run"
        if self.progress is not None:
            self.progress.update(self.task, advance=1, ok=ok)
            return
        now = time.perf_counter()
        if now - self.printed >= PLAIN_SECONDS or self.done == self.total:
            self.printed = now
            rate = self.ran / max(now - self.t0, 1e-9)
            left = duration((self.total - self.done) / rate)
            self.console.print(f"{self.label}: {self.done}/{self.total} episodes, {ok}, {rate:.2f} episodes/s, "
                               f"{left} left", highlight=False, soft_wrap=True)

    def unit(self, result) -> None:
        """Shards are counted through their episodes (`episode`)."""

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _run(out: Path, config, workers: int, options: dict, label: str, backend: str, ray_address: str | None):
    from vimagen.evaluation.policies import PolicyError, PolicyUnreachable
    from vimagen.evaluation.run import EvalError, RunFailed, run_eval

    display = _Progress(label)
    try:
        try:
            return run_eval(out, config, workers=max(1, workers), policy_options=options, on_start=display.start,
                            on_episode=display.episode, backend=backend, ray_address=ray_address)
        finally:
            display.stop()
    except (PolicyUnreachable, RunFailed) as err:
        _fail(str(err), code=1)
    except (EvalError, PolicyError, ValueError) as err:
        _fail(str(err))
    except KeyboardInterrupt as err:
        from vimagen.cliutil import Stopped

        how = ("stopped by SIGTERM", 143) if isinstance(err, Stopped) else ("interrupted", 130)
        _fail(f"{how[0]}; finished shards are kept in {out}: run the same command again to resume", code=how[1])


def eval_command(
    policy: Policy,
    partitions: Partitions = "L1,L2,L3,L4",
    episodes: int = typer.Option(20, help="Episodes per task and partition (seeds --first-seed, +1, ...)."),
    first_seed: int = typer.Option(200_000, "--first-seed", help="Seed of each task's first episode (LLaRA: 200000); "
                                   "another block checks a checkpoint on seeds it was not tuned on."),
    tasks: Tasks = "all",
    format: Format = None,
    out: Out = ...,
    model: Model = None,
    max_steps: MaxSteps = 8,
    on_parse_error: OnParseError = "fail",
    noise: str = typer.Option("", help="Detector noise, e.g. loc=0.5,drop=0.1 (kinds: loc, scale, drop, "
                                       "spurious, label)."),
    noise_on: NoiseOn = "prompt,observations",
    image_order: str = typer.Option(None, help="litevlp-m: collection or interleaved (default: as trained, else "
                                               "collection)."),
    max_history: int = typer.Option(None, help="litevlp-m: at most this many earlier observations (default: as "
                                               "trained, else 4)."),
    force_format: ForceFormat = False,
    workers: Workers = DEFAULT_WORKERS,
    backend: Backend = "local",
    ray_address: RayAddress = None,
    seed: Seed = 0,
    timeout: Timeout = 60.0,
    retries: Retries = 2,
    max_tokens: MaxTokens = None,
    system_prompt: SystemPrompt = "",
    api_key: ApiKey = None,
    record: Record = "policy",
) -> None:
    """Evaluate a policy in closed loop on the evaluation partitions: success per task and partition."""
    from vimagen.cliutil import console
    from vimagen.evaluation.summary import summarise, table

    request = _request_options(policy, format, image_order, max_history, force_format)
    config, options, workers = _checked(
        dict(policy=policy, partitions=partitions, episodes=episodes, tasks=tasks, model=model, max_steps=max_steps,
             on_parse_error=on_parse_error, noise=noise, noise_on=noise_on, first_seed=first_seed,
             max_tokens=max_tokens, system_prompt=system_prompt, record=record, **request),
        dict(model=model, seed=seed, timeout=timeout, retries=retries, api_key=api_key), workers, backend,
        ray_address)
    run = _run(out, config, workers, options, "eval", backend, ray_address)
    summary = summarise(run.rows, config)
    console.print(table(summary))
    budget = sum(len(r.budget_spent) for r in summary.results)
    what = "was already complete" if run.already_complete else f"took {run.seconds:.1f} s"
    console.print(f"{len(run.rows)} episodes, {summary.total('parse_failures')} parse failures, "
                  f"{summary.total('policy_errors')} ended on a policy error, {budget} spent the step budget; "
                  f"this run {what}; wrote {out}/summary.json and summary.md", highlight=False, soft_wrap=True)
    _all_policy_errors(summary)


def _all_policy_errors(summary) -> None:
    """Exit 1 when no episode got as far as an answer the world could act on: every one ended on a policy error."""
    n, errors = summary.total("episodes"), summary.total("policy_errors")
    if n and errors == n:
        first = next(reason for r in summary.results for reason in r.failures)
        _fail(f"every one of the {n} episodes ended on a policy error (first: {first}); fix the policy or its "
              "server and run the command again in a new --out (or remove this one)", code=1)


def sweep_command(
    policy: Policy,
    noise_kind: str = typer.Option("loc", help="The noise kind to vary: loc, scale, drop, spurious or label."),
    levels: str = typer.Option("0,0.2,0.5,0.8", help="Comma list of levels (LiteVLP: 0.2, 0.5, 0.8)."),
    partitions: Partitions = "L1,L2,L3",
    episodes: int = typer.Option(20, help="Episodes per task, partition and level."),
    tasks: Tasks = "all",
    format: Format = None,
    out: Out = ...,
    noise: str = typer.Option("", help="Fixed noise of other kinds added to every cell, e.g. drop=0.1."),
    noise_on: NoiseOn = "prompt,observations",
    model: Model = None,
    max_steps: MaxSteps = 8,
    on_parse_error: OnParseError = "fail",
    workers: Workers = DEFAULT_WORKERS,
    backend: Backend = "local",
    ray_address: RayAddress = None,
    seed: Seed = 0,
    timeout: Timeout = 60.0,
    retries: Retries = 2,
    max_tokens: MaxTokens = None,
    system_prompt: SystemPrompt = "",
    api_key: ApiKey = None,
    force_format: ForceFormat = False,
    record: Record = "policy",
) -> None:
    """Run the evaluation at every level of one noise kind: a success table (CSV, Markdown) and a plot."""
    from detectors import NoiseError
    from vimagen.cliutil import console
    from vimagen.evaluation.run import EvalError
    from vimagen.evaluation.sweep import parse_levels

    request = _request_options(policy, format, None, None, force_format)
    try:
        grid = parse_levels(levels, noise_kind)
    except (EvalError, NoiseError) as err:
        _fail(str(err))
    base, options, workers = _checked(
        dict(policy=policy, partitions=partitions, episodes=episodes, tasks=tasks, model=model, max_steps=max_steps,
             on_parse_error=on_parse_error, noise=noise, noise_on=noise_on, max_tokens=max_tokens,
             system_prompt=system_prompt, record=record, **request),
        dict(model=model, seed=seed, timeout=timeout, retries=retries, api_key=api_key), workers, backend,
        ray_address)
    result = _run_cells(out, base, noise_kind, grid, workers, options, backend, ray_address)
    console.print(_sweep_table(policy, noise_kind, grid, result))
    pf = sum(s.total("parse_failures") for s in result.summaries.values())
    pe = sum(s.total("policy_errors") for s in result.summaries.values())
    console.print(f"{pf} parse failures, {pe} episodes ended on a policy error; wrote {out}/sweep.csv, sweep.md, "
                  "sweep.png and sweep.svg", highlight=False, soft_wrap=True)
    for s in result.summaries.values():
        _all_policy_errors(s)


def _run_cells(out: Path, base, noise_kind: str, grid: tuple[float, ...], workers: int, options: dict, backend: str,
               ray_address: str | None):
    """Every cell of the sweep, each with its own progress display (one live at a time); one-line errors."""
    from detectors import NoiseError
    from vimagen.evaluation.policies import PolicyError, PolicyUnreachable
    from vimagen.evaluation.run import EvalError, RunFailed
    from vimagen.evaluation.sweep import run_sweep

    current: list[_Progress] = []  # one live display at a time: each cell stops the one before

    def stop() -> None:
        while current:
            current.pop().stop()

    def cell(level: float) -> dict:
        display = _Progress(f"{noise_kind}={level:g}")

        def start(total, done):
            stop()
            current.append(display)
            display.start(total, done)

        return {"on_start": start, "on_episode": display.episode}

    try:
        try:
            result = run_sweep(out, base, noise_kind, grid, workers, options, on_cell=cell, backend=backend,
                               ray_address=ray_address)
        finally:
            stop()
    except (PolicyUnreachable, RunFailed) as err:
        _fail(str(err), code=1)
    except (EvalError, PolicyError, NoiseError, ValueError) as err:
        _fail(str(err))
    except KeyboardInterrupt as err:
        from vimagen.cliutil import Stopped

        how = ("stopped by SIGTERM", 143) if isinstance(err, Stopped) else ("interrupted", 130)
        _fail(f"{how[0]}; finished cells and shards are kept in {out}: run the same command again to resume",
              code=how[1])
    return result


def _sweep_table(policy: str, noise_kind: str, grid: tuple[float, ...], result):
    """Mean success per partition and level, with its interval and the drop against the first level."""
    from rich.table import Table

    from vimagen.evaluation.summary import interval_text
    from vimagen.evaluation.sweep import drop, drop_text

    t = Table(title=f"{policy}: success % [Wilson 95 %] vs {noise_kind} noise (mean over tasks; drop = points lost "
                    f"against level {grid[0]:g})")
    t.add_column("partition")
    for level in grid:
        t.add_column(f"{noise_kind}={level:g}", justify="right")
    first = result.summaries[grid[0]]
    def cell(p: str, level: float) -> str:
        summary = result.summaries[level]
        text = f"{summary.mean(p):.1f} [{interval_text(*summary.pooled(p))}]"
        return text if level == grid[0] else f"{text} drop {drop_text(drop(first.mean(p), summary.mean(p)))}"

    for p in first.partitions():
        t.add_row(p, *(cell(p, lv) for lv in grid))
    return t


def compare_command(
    sweeps: list[Path] = typer.Argument(..., help="Finished sweep directories (`vimagen sweep --out`)."),
    out: Path = typer.Option(..., "--out", help="Path stem of the plot and table: OUT.png, OUT.svg and OUT.md."),
) -> None:
    """Draw several sweeps of one noise kind in one plot, with 95 % intervals (e.g. a learned policy and the
    detector-oracle), and print their table."""
    from vimagen.cliutil import console
    from vimagen.evaluation.compare import compare
    from vimagen.evaluation.run import EvalError

    try:
        table, paths = compare(sweeps, out)
    except EvalError as err:
        _fail(str(err))
    console.print(table, highlight=False, soft_wrap=True)
    console.print(f"wrote {', '.join(str(p) for p in paths)}", highlight=False, soft_wrap=True)


def first_actions_command(
    evaluations: list[Path] = typer.Argument(..., help="Finished evaluation directories (`vimagen eval --out`)."),
    out: Path = typer.Option(None, "--out", help="Also write the tables to this Markdown file (new, or one this "
                                                 "command wrote)."),
) -> None:
    """Where each episode's first action went, against the oracle's in the same scene: picked on and named as the
    oracle's first object, one it moves later, one it leaves in place, or none (vimagen/evaluation/first_action.py)."""
    from vimagen.cliutil import UsageError, check_apart, check_out_path, console
    from vimagen.evaluation.first_action import MARK, by_task, first_actions, markdown, read_rows
    from vimagen.evaluation.run import EvalError
    from vimagen.sim.world import World
    from vimagen.writers import write_text_atomic

    mark = f"{MARK} {json.dumps([str(d.resolve()) for d in evaluations])} -->"
    if out is not None:
        try:
            check_out_path(out, directory=False)
            check_apart(out, evaluations)
        except UsageError as err:
            _fail(str(err))
        _check_first_actions_out(out, mark)
    try:
        rows = [(d, read_rows(d)) for d in evaluations]
    except EvalError as err:
        _fail(str(err))
    world, oracles = World(), {}
    text = "\n".join(markdown(by_task(first_actions(r, world, oracles)), str(d)) for d, r in rows)
    console.print(text, highlight=False, soft_wrap=True, markup=False)
    if out is not None:
        write_text_atomic(out, mark + "\n\n" + text)
        console.print(f"wrote {out}", highlight=False, soft_wrap=True)


def _check_first_actions_out(out: Path, mark: str) -> None:
    """--out may be new, or a file this command wrote from the same evaluations; anything else is refused."""
    from vimagen.evaluation.first_action import MARK

    if not out.exists():
        return
    first = out.read_text(errors="replace").split("\n", 1)[0]
    if not first.startswith(MARK):
        _fail(f"{out} exists and was not written by `vimagen first-actions`; choose another --out")
    if first != mark:
        made = first[len(MARK):].removesuffix("-->").strip()
        _fail(f"{out} holds the first actions of other evaluations ({made}); choose another --out or delete it")
