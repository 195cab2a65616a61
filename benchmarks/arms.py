"""The arms of a learning-loop comparison side by side: each one `benchmarks/learn.py` run on the same tasks and seeds.

    python benchmarks/arms.py a=lh-a b=lh-b c=lh-c      # LABEL=WORK of learn.py runs, the first is the reference

For issue 28's claims: (a) litevlp-m with MOC, (b) litevlp-m without MOC for the same steps, (c) d-inbc for the
same wall-clock budget. What it prints, from each WORK/report.json and WORK/run:
- the arms: format, MOC, the steps trained, the training clock and its seconds a step (evaluations during training
  included);
- per partition, per task: each arm's closed-loop success with n and its Wilson 95 % interval, the mean over the
  tasks, the first answers that parse, and each other arm's difference from the first with Newcombe's 95 % interval
  for a difference of two rates (the hybrid score interval built on the two Wilson intervals);
- with --first-actions, where each arm's first actions went on L1 (vimagen/evaluation/first_action.py).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from learn import LearnOptions, curve, trained_seconds  # noqa: E402  (benchmarks/ is not a package)

from vimagen.evaluation.summary import wilson  # noqa: E402  (Wilson 95 % interval, percent)


@dataclass(frozen=True)
class Arm:
    """One learn.py run: its label, options (as report.json writes them) and final figures per partition."""

    label: str
    work: Path
    args: dict[str, str]
    partitions: dict[str, dict[str, dict]]  # partition -> "untrained"/"trained" -> task -> n, success, first_parsed
    steps: int
    seconds: float | None

    @classmethod
    def load(cls, label: str, work: Path) -> Arm:
        report = work / "report.json"
        if not report.exists():
            sys.exit(f"arms: {work} has no report.json; run benchmarks/learn.py --work {work} to the end first")
        data = json.loads(report.read_text())
        partitions = data.get("partitions") or {"L1": {"untrained": data["untrained"], "trained": data["trained"]}}
        rows = curve(work / "run")
        return cls(label, work, data["args"], partitions, max((r["step"] for r in rows), default=0),
                   trained_seconds(work / "run"))

    @property
    def options(self) -> LearnOptions:
        """The run's format, tasks, MOC and start as learn.py read them (report.json writes each option as text,
        None as "None")."""
        moc = {"True": True, "False": False}.get(self.args.get("moc", "None"))
        start = self.args.get("init_from", "None")
        return LearnOptions(format=self.args["format"], tasks=self.args.get("tasks", ""), moc=moc,
                            init_from=None if start == "None" else Path(start))

    @property
    def moc(self) -> str:
        return "on" if self.options.uses_moc else "off"


def rate(figures: dict, task: str | None = None) -> tuple[int, int]:
    """Successes and episodes of one task, or of all tasks together."""
    rows = [figures.get(task, {})] if task else list(figures.values())
    return sum(r.get("success", 0) for r in rows), sum(r.get("n", 0) for r in rows)


def newcombe(a: tuple[int, int], b: tuple[int, int]) -> tuple[float, float, float]:
    """The difference of two rates in points (a - b) and its 95 % interval (Newcombe's method 10)."""
    (sa, na), (sb, nb) = a, b
    pa, pb = 100 * sa / max(na, 1), 100 * sb / max(nb, 1)
    (la, ua), (lb, ub) = wilson(sa, na), wilson(sb, nb)
    d = pa - pb
    return d, d - math.hypot(pa - la, ub - pb), d + math.hypot(ua - pa, pb - lb)


def cell(s: int, n: int) -> str:
    lo, hi = wilson(s, n)
    return f"{100 * s / max(n, 1):.1f} ({lo:.0f}-{hi:.0f}, n={n})"


def arms_table(arms: list[Arm]) -> list[str]:
    lines = ["| arm | work | format | MOC | start | steps | training clock (min) | s a step |",
             "|---|---|---|---|---|---|---|---|"]
    for a in arms:
        minutes = "" if a.seconds is None else f"{a.seconds / 60:.1f}"
        per_step = "" if a.seconds is None or not a.steps else f"{a.seconds / a.steps:.3f}"
        start = a.options.init_from or f"random {a.args.get('preset', '')}".strip()
        lines.append(f"| {a.label} | {a.work.name} | {a.args['format']} | {a.moc} | {start} | {a.steps} | {minutes} | "
                     f"{per_step} |")
    return lines + [""]


def partition_table(arms: list[Arm], partition: str) -> list[str]:
    ref, others = arms[0], arms[1:]
    named = [t for a in arms for t in a.options.task_names]
    found = [t for a in arms for t in a.partitions.get(partition, {}).get("trained", {})]
    tasks = [t for t in dict.fromkeys(named + found) if t in found]  # in the order the runs were asked for
    trained = [a.partitions.get(partition, {}).get("trained", {}) for a in arms]
    head = ["task", *(f"{a.label}: success % (95 % CI, n)" for a in arms),
            *(f"{ref.label} - {o.label} (points, 95 % CI)" for o in others)]
    lines = [f"Closed loop, {partition} (trained models; the mean row pools the tasks' episodes):", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task in [*tasks, None]:
        rates = [rate(t, task) for t in trained]
        diffs = [newcombe(rates[0], r) for r in rates[1:]]
        name = task or "**all tasks**"
        lines.append(f"| {name} | " + " | ".join(cell(*r) for r in rates) + "".join(
            f" | {d:+.1f} ({lo:+.0f} to {hi:+.0f})" for d, lo, hi in diffs) + " |")
    parsed = [(sum(r.get("first_parsed", 0) for r in t.values()), rate(t)[1]) for t in trained]
    untrained = [rate(a.partitions.get(partition, {}).get("untrained", {})) for a in arms]
    lines.append("| first answers parsed | " + " | ".join(f"{p}/{n}" for p, n in parsed) + " |" * len(others) + " |")
    start = "start (untrained or --init-from)" if any(a.options.init_from for a in arms) else "untrained model"
    lines.append(f"| {start} | " + " | ".join(cell(*r) for r in untrained) + " |" * len(others) + " |")
    return lines + [""]


def first_action_table(arms: list[Arm]) -> list[str]:
    """Where each arm's first actions went on L1 (`vimagen first-actions` of WORK/eval-trained): counts of the
    picks, then of the names, as the oracle's first object / one it moves later / one it leaves / none, then the
    picks on the object the answer names, of the answers that name an object of the scene."""
    from vimagen.evaluation.first_action import CLASSES, NEAR_M, PUSH, by_task, first_actions, read_rows
    from vimagen.sim.world import World

    world, oracles = World(), {}
    tables = [{t.task: t for t in by_task(first_actions(read_rows(a.work / "eval-trained"), world, oracles))}
              for a in arms]
    head = ["task", *(f"{a.label}: {what}" for a in arms for what in ("picked on", "named", "picked on the named"))]
    lines = [f"First actions, L1 (trained models; each cell: {' / '.join(CLASSES)} of n; on: within "
             f"{NEAR_M * 100:.0f} cm of the object's centre; n leaves out pushes and counts unparsed answers; "
             "`vimagen first-actions`):", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for task in dict.fromkeys(t for table in tables for t in table):
        cells = []
        for table in tables:
            t = table.get(task)
            for counts in ((t.picked, t.named) if t else ({}, {})):
                n = t.episodes - counts.get(PUSH, 0) if t else 0
                cells.append(" / ".join(str(counts.get(c, 0)) for c in CLASSES) + f" of {n}" if n else
                             "pushes" if t else "")
            cells.append(f"{t.on_named} of {t.naming}" if t and t.naming else "")
        lines.append(f"| {'**all**' if task == 'all' else task} | " + " | ".join(cells) + " |")
    return lines + [""]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("arms", nargs="+", metavar="LABEL=WORK", help="learn.py work directories, the reference first")
    p.add_argument("--first-actions", action="store_true",
                   help="add where each arm's first actions went on L1 (plays the oracle again on every seed)")
    args = p.parse_args(argv)
    if bad := [a for a in args.arms if "=" not in a]:
        sys.exit(f"arms: give each arm as LABEL=WORK (got {bad[0]!r})")
    arms = [Arm.load(label, Path(work)) for label, work in (a.split("=", 1) for a in args.arms)]
    lines = ["# Arms side by side", "", *arms_table(arms)]
    for partition in dict.fromkeys(p for a in arms for p in a.partitions):
        lines += partition_table(arms, partition)
    if args.first_actions:
        lines += first_action_table(arms)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
