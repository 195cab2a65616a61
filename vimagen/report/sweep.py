"""The report of a sweep (`vimagen sweep --out S`): the plot and the table of evaluation/sweep.py (success per task
and level with Wilson 95 % intervals, drop against the lowest level), each cell linking to the report of its level's
evaluation, which is written inside this one (report/evaluation.py) in the folder the sweep gives that level."""
from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlencode

from vimagen.evaluation.sweep import SWEEP_META, SweepResult, cell_dir, drop_text, plot
from vimagen.report.evaluation import EvalRunView, is_evaluation, read_evaluation, write_evaluation
from vimagen.report.site import ReportError, Site


@dataclass(frozen=True)
class SweepCell:
    level: float
    success: float
    low: float
    high: float
    episodes: int
    drop: str
    href: str  # the list of this cell's episodes, in its level's report


@dataclass(frozen=True)
class SweepLine:
    partition: str
    task: str  # "mean" for the partition's mean over tasks
    cells: list[SweepCell]


@dataclass
class SweepView:
    path: Path
    kind: str
    levels: tuple[float, ...]  # every level of the sweep
    cells: dict[float, EvalRunView]  # the levels evaluated so far
    result: SweepResult

    @property
    def complete(self) -> bool:
        return len(self.cells) == len(self.levels) and all(c.complete for c in self.cells.values())


def is_sweep(path: Path) -> bool:
    try:
        return json.loads((path / SWEEP_META).read_text()).get("kind") == "sweep"
    except (OSError, ValueError, AttributeError):
        return False


def folder(sweep: SweepView, level: float) -> str:
    """The level's folder, in the sweep and in its report alike (`loc=0.5`)."""
    return cell_dir(Path(), sweep.kind, level).name


def read_sweep(path: Path) -> SweepView:
    """The sweep at `path`, with every level evaluated so far. Raises ReportError for a sweep.json that is not a
    sweep's or a sweep with no level evaluated yet."""
    try:
        meta = json.loads((path / SWEEP_META).read_text())
        kind, levels = meta["noise_kind"], tuple(float(v) for v in meta["levels"])
    except (OSError, ValueError, KeyError, TypeError):
        raise ReportError(f"{path / SWEEP_META} is not a sweep's record; run `vimagen sweep` again") from None
    cells = {level: read_evaluation(cell_dir(path, kind, level)) for level in levels
             if is_evaluation(cell_dir(path, kind, level))}
    if not cells:
        raise ReportError(f"sweep {path} has no level evaluated yet; report it once `vimagen sweep` has run one")
    done = tuple(level for level in levels if level in cells)
    return SweepView(path, kind, levels, cells, SweepResult(kind, done, {k: v.summary for k, v in cells.items()}, {}))


def sweep_lines(sweep: SweepView) -> list[SweepLine]:
    """The table's lines: one per partition and task (then each partition's mean), a cell per level."""
    cells: dict[tuple[str, str], list[SweepCell]] = {}
    for r in sweep.result.rows():
        query = {"partition": r["partition"]} | ({} if r["task"] == "mean" else {"task": r["task"]})
        href = f"{folder(sweep, r['level'])}/index.html#{urlencode(query)}"
        cells.setdefault((r["partition"], r["task"]), []).append(
            SweepCell(r["level"], r["success"], r["ci95_low"], r["ci95_high"], r["episodes"], drop_text(r["drop"]),
                      href))
    return [SweepLine(p, t, c) for (p, t), c in cells.items()]


def write_sweep(site: Site, sweep: SweepView, title: str,
                on_episode: Callable[[], None] | None = None) -> int:
    """Write each level's evaluation report, the plot and the sweep's index; returns the episode pages written."""
    new = 0
    for level, run in sweep.cells.items():
        new += write_evaluation(site.part(folder(sweep, level)), run, f"{title}: {sweep.kind}={level:g}",
                                up="../index.html", on_episode=on_episode)
    plot(site.path("sweep.png"), sweep.result)
    policy = sweep.cells[sweep.result.levels[0]].config.get("policy")
    site.page("index.html", "sweep.html", title=title, sweep=sweep, lines=sweep_lines(sweep), policy=policy,
              folders={level: folder(sweep, level) for level in sweep.cells})
    return new
