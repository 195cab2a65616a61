"""Success per task and partition, as LLaRA and LiteVLP report it: a table, summary.json and summary.md.

A partition's figure is the mean over its tasks of each task's success rate (LLaRA's and LiteVLP's average).
Episodes that spent the step budget, parse failures and policy errors (the policy or its server failed to answer)
are listed apart, never folded into other failures. Every rate carries its n and a Wilson 95 % interval: every
task of a partition has the same number of episodes, so the mean over tasks is the pooled rate of the partition's
episodes and its interval is the Wilson interval of that pool.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

from vimagen.evaluation.loop import is_policy_error
from vimagen.sim.partitions import PARTITION_TASKS, PARTITIONS
from vimagen.writers import write_json_atomic, write_text_atomic

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a success rate, in percent: (low, high); (0, 100) when n is 0."""
    if n <= 0:
        return 0.0, 100.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    low = 0.0 if successes <= 0 else 100.0 * max(0.0, centre - half)  # exact at the ends: no float residue
    high = 100.0 if successes >= n else 100.0 * min(1.0, centre + half)
    return low, high


def interval_text(successes: int, n: int) -> str:
    low, high = wilson(successes, n)
    return f"{low:.0f}-{high:.0f}"


@dataclass
class TaskResult:
    partition: str
    task: str
    episodes: int = 0
    successes: int = 0
    parse_failures: int = 0
    policy_errors: int = 0  # episodes that ended because the policy raised (its server failed, its code did)
    steps: int = 0
    budget_spent: list[int] = field(default_factory=list)  # seeds whose episode spent the step budget
    failures: dict[str, int] = field(default_factory=dict)  # reason -> episodes
    mean_latency_s: float = 0.0

    @property
    def success(self) -> float:
        """Success rate in percent."""
        return 100.0 * self.successes / self.episodes if self.episodes else 0.0

    @property
    def ci95(self) -> tuple[float, float]:
        return wilson(self.successes, self.episodes)


@dataclass
class Summary:
    config: dict
    results: list[TaskResult]

    def partitions(self) -> list[str]:
        return [p for p in PARTITIONS if any(r.partition == p for r in self.results)]

    def tasks(self) -> list[str]:
        order = [t for p in PARTITIONS for t in PARTITION_TASKS[p]]
        seen = {r.task for r in self.results}
        return [t for t in dict.fromkeys(order) if t in seen]

    def get(self, partition: str, task: str) -> TaskResult | None:
        for r in self.results:
            if r.partition == partition and r.task == task:
                return r
        return None

    def mean(self, partition: str) -> float:
        """Mean over the partition's tasks of their success rates (percent)."""
        rates = [r.success for r in self.results if r.partition == partition]
        return sum(rates) / len(rates) if rates else 0.0

    def pooled(self, partition: str) -> tuple[int, int]:
        """(successes, episodes) of the partition's tasks together."""
        rs = [r for r in self.results if r.partition == partition]
        return sum(r.successes for r in rs), sum(r.episodes for r in rs)

    def mean_ci95(self, partition: str) -> tuple[float, float]:
        return wilson(*self.pooled(partition))

    def total(self, what: str) -> int:
        return sum(getattr(r, what) for r in self.results)

    def to_dict(self) -> dict:
        parts = {}
        for p in self.partitions():
            rs = [r for r in self.results if r.partition == p]
            parts[p] = {
                "success": round(self.mean(p), 2),
                "ci95": [round(x, 2) for x in self.mean_ci95(p)],
                "episodes": sum(r.episodes for r in rs),
                "successes": sum(r.successes for r in rs),
                "parse_failures": sum(r.parse_failures for r in rs),
                "policy_errors": sum(r.policy_errors for r in rs),
                "budget_spent": {r.task: r.budget_spent for r in rs if r.budget_spent},
                "tasks": {r.task: {**asdict(r), "success": round(r.success, 2), "n": r.episodes,
                                   "ci95": [round(x, 2) for x in r.ci95]} for r in rs},
            }
        return {"config": self.config, "interval": "Wilson score, 95 %", "partitions": parts}


def summarise(rows: list[dict], config) -> Summary:
    """The per-task results of evaluated episodes (rows with the columns of records.SUMMARY_COLUMNS)."""
    by_key: dict[tuple[str, str], TaskResult] = {}
    latencies: dict[tuple[str, str], list[float]] = {}
    reasons: dict[tuple[str, str], Counter] = {}
    for row in rows:
        key = (row["partition"], row["task"])
        r = by_key.setdefault(key, TaskResult(*key))
        r.episodes += 1
        r.successes += bool(row["success"])
        r.parse_failures += row["parse_failures"]
        r.policy_errors += is_policy_error(row["failure"])
        r.steps += row["steps"]
        if row["budget_spent"]:
            r.budget_spent.append(row["seed"])
        if not row["success"]:
            reason = (row["failure"] or "unknown").split(":")[0] if row["parse_failures"] else row["failure"]
            reasons.setdefault(key, Counter())[reason or "unknown"] += 1
        latencies.setdefault(key, []).extend(s["latency_s"] for s in row["step_records"])
    for key, r in by_key.items():
        r.failures = dict(reasons.get(key, Counter()).most_common())
        lat = latencies.get(key) or [0.0]
        r.mean_latency_s = round(sum(lat) / len(lat), 6)
        r.budget_spent.sort()
    cfg = config.to_dict() if hasattr(config, "to_dict") else dict(config)
    order = {p: i for i, p in enumerate(PARTITIONS)}
    results = sorted(by_key.values(), key=lambda r: (order[r.partition], r.task))
    return Summary(cfg, results)


def _cell(r: TaskResult | None, interval: bool = True) -> str:
    if r is None:
        return ""
    return f"{r.success:.1f} [{interval_text(r.successes, r.episodes)}]" if interval else f"{r.success:.1f}"


def _mean_cell(summary: Summary, p: str) -> str:
    return f"{summary.mean(p):.1f} [{interval_text(*summary.pooled(p))}]"


def markdown(summary: Summary) -> str:
    """summary.md: success % per task (rows) and partition (columns), the mean over tasks, then notes."""
    parts = summary.partitions()
    lines = ["| task | " + " | ".join(parts) + " |", "|---|" + "---:|" * len(parts)]
    for t in summary.tasks():
        lines.append(f"| {t} | " + " | ".join(_cell(summary.get(p, t)) for p in parts) + " |")
    lines.append("| **mean over tasks** | " + " | ".join(f"**{_mean_cell(summary, p)}**" for p in parts) + " |")
    c = summary.config
    head = [f"# Evaluation of `{c.get('policy')}`", "",
            f"format {c.get('format')}, {c.get('episodes')} episodes per task (seeds {c.get('first_seed')}+), at most "
            f"{c.get('max_steps')} steps, noise `{c.get('noise') or 'none'}`"
            + (f" on {', '.join(c.get('noise_on') or [])}" if c.get("noise") else "") + ". "
            "Each cell: success % [Wilson 95 % interval] over n = the episodes of that task (the mean over tasks: "
            "over all the partition's episodes).", ""]
    notes = [""]
    for p in parts:
        rs = [r for r in summary.results if r.partition == p]
        pf = sum(r.parse_failures for r in rs)
        pe = sum(r.policy_errors for r in rs)
        budget = [f"{r.task} {r.budget_spent}" for r in rs if r.budget_spent]
        notes.append(f"- {p}: {sum(r.successes for r in rs)}/{sum(r.episodes for r in rs)} episodes succeeded "
                     f"(n = {rs[0].episodes} per task), {pf} parse failures, {pe} episodes ended on a policy error"
                     + (f"; step budget spent: {'; '.join(budget)}" if budget else ""))
    return "\n".join(head + lines + notes) + "\n"


def table(summary: Summary):
    """The same table for the terminal (rich)."""
    from rich import box
    from rich.table import Table

    parts = summary.partitions()
    t = Table(title=f"success % [Wilson 95 % interval] of {summary.config.get('policy')}", box=box.SIMPLE_HEAD)
    t.add_column("task", no_wrap=True)
    for p in parts:
        t.add_column(p, justify="right")
    names = summary.tasks()
    for i, name in enumerate(names):
        t.add_row(name, *(_cell(summary.get(p, name)) for p in parts), end_section=i == len(names) - 1)
    t.add_row("mean over tasks", *(_mean_cell(summary, p) for p in parts), style="bold")
    return t


def write_summary(out: Path, summary: Summary) -> None:
    write_json_atomic(Path(out) / "summary.json", summary.to_dict())
    write_text_atomic(Path(out) / "summary.md", markdown(summary))
