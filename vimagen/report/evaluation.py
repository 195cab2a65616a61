"""The report of an evaluation (`vimagen eval --out RUN`): the per-task table with n and Wilson 95 % intervals
(evaluation/summary.py's own), the list of every episode filterable by task, partition and outcome, and a page
per episode (report/episode.py).

The run is read through its eval.json and the shards it records as finished, so a run still going (or stopped)
gives the report of what it has done so far, said on the page.
"""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from vimagen.evaluation.loop import BUDGET_SPENT, is_policy_error
from vimagen.evaluation.run import EVAL_META, KIND, EvalConfig, EvalError, plan, read_rows
from vimagen.evaluation.summary import Summary, TaskResult, summarise
from vimagen.records import episode_id
from vimagen.report.episode import page_name, thumbnail, write_episode
from vimagen.report.site import DamagedInput, ReportError, Site
from vimagen.sim.partitions import PARTITIONS

OUTCOMES = ("success", "parse failure", "policy error", "step budget spent", "other failure")


def outcome(row: dict) -> str:
    """How the episode ended, one of OUTCOMES (the outcomes `vimagen eval` counts apart)."""
    failure = row["failure"] or ""
    if row["success"]:
        return "success"
    if is_policy_error(failure):
        return "policy error"
    if failure.startswith("parse failure"):
        return "parse failure"
    if failure == BUDGET_SPENT:
        return "step budget spent"
    return "other failure"


@dataclass(frozen=True)
class EpisodeEntry:
    """One row of an episode list (evaluations and datasets)."""

    episode_id: str
    task: str
    partition: str
    seed: int
    outcome: str
    steps: int
    reason: str  # the failure as the run wrote it ("" for a success)
    href: str
    thumb: str


@dataclass
class EvalRunView:
    """What the report of one evaluation shows."""

    path: Path
    config: dict
    summary: Summary
    entries: list[EpisodeEntry]
    shards: list[str]  # the finished shards read
    planned: int  # shards the run plans

    @property
    def complete(self) -> bool:
        return len(self.shards) == self.planned


def is_evaluation(path: Path) -> bool:
    try:
        return json.loads((path / EVAL_META).read_text()).get("kind") == KIND
    except (OSError, ValueError, AttributeError):
        return False


def read_evaluation(path: Path) -> EvalRunView:
    """The evaluation at `path`: its options, the rows of its finished shards and their summary. Raises
    ReportError for a run whose eval.json is unreadable or that has no finished shard yet."""
    try:
        meta = json.loads((path / EVAL_META).read_text())
        config = EvalConfig.from_dict(meta["config"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ReportError(f"{path / EVAL_META} is not an evaluation's record ({err}); run `vimagen eval` "
                          f"again") from None
    units = plan(config)
    recorded = meta.get("outputs") or {}
    done = [u for u in units if (path / u.shard_name).is_file() and (u.shard_name in recorded or
                                                                      "outputs" not in meta)]
    if not done:
        raise ReportError(f"evaluation {path} has no finished shard yet; report it once `vimagen eval` has "
                          f"finished one")
    try:
        rows = read_rows(path, done)
    except (OSError, EvalError, pa.ArrowException) as err:
        raise DamagedInput(f"evaluation {path} has a damaged shard ({str(err).splitlines()[0]}); run the same "
                          f"`vimagen eval` again to evaluate it again") from None
    summary = summarise(rows, config)
    order = {p: i for i, p in enumerate(PARTITIONS)}
    tasks = {t: i for i, t in enumerate(summary.tasks())}
    rows.sort(key=lambda r: (order[r["partition"]], tasks[r["task"]], r["seed"]))
    entries = []
    for r in rows:
        eid = episode_id(r["task"], r["partition"], r["seed"])
        entries.append(EpisodeEntry(eid, r["task"], r["partition"], r["seed"], outcome(r), r["steps"],
                                    r["failure"] or "", page_name(eid), thumbnail(eid)))
    return EvalRunView(path, config.to_dict(), summary, entries, [u.shard_name for u in done], len(units))


@dataclass(frozen=True)
class TaskLine:
    """A line of the per-task table: a task of a partition, or the partition's mean over its tasks."""

    partition: str
    task: str  # "" for the mean line
    n: int
    successes: int
    success: float
    low: float
    high: float
    parse_failures: int = 0
    policy_errors: int = 0
    budget_spent: int = 0
    latency_ms: float | None = None


def task_lines(summary: Summary) -> list[TaskLine]:
    lines = []
    for p in summary.partitions():
        results: list[TaskResult] = [r for r in summary.results if r.partition == p]
        for t in summary.tasks():
            r = summary.get(p, t)
            if r is not None:
                lines.append(TaskLine(p, t, r.episodes, r.successes, r.success, *r.ci95, r.parse_failures,
                                      r.policy_errors, len(r.budget_spent), 1000 * r.mean_latency_s))
        k, n = summary.pooled(p)
        lines.append(TaskLine(p, "", n, k, summary.mean(p), *summary.mean_ci95(p),
                              sum(r.parse_failures for r in results), sum(r.policy_errors for r in results),
                              sum(len(r.budget_spent) for r in results)))
    return lines


def config_facts(config: dict) -> list[tuple[str, str]]:
    """The run's options worth a line on each page."""
    noise = config.get("noise") or "none"
    return [("policy", str(config.get("policy"))), ("format", str(config.get("format"))),
            ("noise", noise + (f" on {', '.join(config.get('noise_on') or [])}" if config.get("noise") else "")),
            ("step budget", str(config.get("max_steps"))), ("record", str(config.get("record")))]


def write_evaluation(site: Site, run: EvalRunView, title: str, up: str | None = None,
                     on_episode: Callable[[], None] | None = None) -> int:
    """Write the run's index (this part's index.html) and every episode page not yet written. `up`: a link back to
    the report this one sits in. Returns the pages written now."""
    new = 0
    pending = {e.episode_id for e in run.entries if not site.exists(e.href)}
    facts = config_facts(run.config)
    for shard in run.shards:
        f = pq.ParquetFile(run.path / shard)
        if not pending.intersection(f.read(columns=["episode_id"]).column(0).to_pylist()):
            continue  # every page of this shard is written: its images are not even read
        for batch in f.iter_batches(batch_size=8):
            for row in batch.to_pylist():
                if row["episode_id"] not in pending:
                    continue
                ending = outcome(row)
                write_episode(site, row, [("outcome", ending)] + ([("why", row["failure"])] if row["failure"] else [])
                              + [("steps", str(row["steps"])), ("parse failures", str(row["parse_failures"]))]
                              + facts, "../index.html")
                new += 1
                if on_episode is not None:
                    on_episode()
    site.page("index.html", "evaluation.html", title=title, run=run, lines=task_lines(run.summary),
              facts=facts, outcomes=OUTCOMES, up=up)
    return new
