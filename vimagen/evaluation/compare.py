"""Several sweeps in one plot and one table: a learned policy's robustness curve beside the detector-oracle's.

Each sweep directory is read through its `sweep.json` (the policy, the noise kind) and `sweep.csv` (per task and
level: episodes and success). A curve is a partition's mean over tasks with a Wilson 95 % interval from the pooled
episodes (every task of a sweep has the same episode count, so the pooled rate is the mean of the task rates).
"""
from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from vimagen.evaluation.run import EvalError
from vimagen.evaluation.summary import wilson
from vimagen.writers import atomic_path, write_text_atomic


@dataclass(frozen=True)
class CurvePoint:
    level: float
    episodes: int
    successes: int

    @property
    def success(self) -> float:
        return 100.0 * self.successes / self.episodes if self.episodes else 0.0

    def interval(self) -> tuple[float, float]:
        """Wilson 95 % interval (percent)."""
        return wilson(self.successes, self.episodes)


@dataclass(frozen=True)
class Curve:
    label: str  # the sweep's policy (and partition)
    kind: str
    partition: str
    points: tuple[CurvePoint, ...]


def read_sweep(directory: str | Path) -> list[Curve]:
    """The curves (one per partition) of a finished sweep. Raises EvalError naming what is missing."""
    path = Path(directory)
    meta_path, table = path / "sweep.json", path / "sweep.csv"
    if not meta_path.is_file() or not table.is_file():
        raise EvalError(f"{path} is not a finished sweep (no sweep.json / sweep.csv); run `vimagen sweep` there first")
    try:
        meta = json.loads(meta_path.read_text())
        policy, kind = meta["base"]["policy"], meta["noise_kind"]
    except (ValueError, KeyError, TypeError):
        raise EvalError(f"{meta_path} is not a sweep's record; run `vimagen sweep` again") from None
    counts: dict[tuple[str, float], list[int]] = {}
    with table.open(newline="") as f:
        for row in csv.DictReader(f):
            if row.get("task") == "mean":
                continue
            try:
                level, n, rate = float(row["level"]), int(row["episodes"]), float(row["success"])
            except (KeyError, ValueError):
                raise EvalError(f"{table} has a malformed row; run `vimagen sweep` again to rewrite it") from None
            c = counts.setdefault((row["partition"], level), [0, 0])
            c[0] += n
            c[1] += round(rate * n / 100)
    partitions = list(dict.fromkeys(p for p, _ in counts))
    curves = []
    for p in partitions:
        points = tuple(CurvePoint(level, *counts[(q, level)]) for q, level in sorted(counts) if q == p)
        curves.append(Curve(policy, kind, p, points))
    if not curves:
        raise EvalError(f"{table} holds no results; run `vimagen sweep` again")
    return curves


def markdown(curves: list[Curve]) -> str:
    levels = sorted({pt.level for c in curves for pt in c.points})
    head = "| policy | partition | " + " | ".join(f"{curves[0].kind}={lv:g}" for lv in levels) + " |"
    lines = [head, "|---|---|" + "---:|" * len(levels)]
    for c in curves:
        by = {pt.level: pt for pt in c.points}
        cells = []
        for lv in levels:
            pt = by.get(lv)
            if pt is None:
                cells.append("")
            else:
                lo, hi = pt.interval()
                cells.append(f"{pt.success:.1f} [{lo:.0f}-{hi:.0f}] (n={pt.episodes})")
        lines.append(f"| {c.label} | {c.partition} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot(curves: list[Curve], out: Path) -> list[Path]:
    """One line per (sweep, partition) with 95 % error bars; PNG and SVG (written by temporary name, then renamed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=120)
    for c in curves:
        xs = [pt.level for pt in c.points]
        ys = [pt.success for pt in c.points]
        bounds = [pt.interval() for pt in c.points]  # Wilson: exact at 0 and 100 %, so no bar is negative
        lo = [pt.success - low for pt, (low, _) in zip(c.points, bounds)]
        hi = [high - pt.success for pt, (_, high) in zip(c.points, bounds)]
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=f"{c.label} ({c.partition})")
    ax.set_xlabel(f"{curves[0].kind} noise level")
    ax.set_ylabel("success (%), mean over tasks, 95 % CI")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"success vs {curves[0].kind} noise", fontsize=10)
    fig.tight_layout()
    written = []
    for suffix in (".png", ".svg"):
        target = out.with_suffix(suffix)
        with atomic_path(target) as tmp:
            fig.savefig(tmp, format=suffix[1:])
        written.append(target)
    plt.close(fig)
    return written


def compare(directories: list[str | Path], out: str | Path) -> tuple[str, list[Path]]:
    """Read the sweeps, check they vary the same noise kind, write OUT.png/.svg and OUT.md; returns the table."""
    curves = [c for d in directories for c in read_sweep(d)]
    kinds = {c.kind for c in curves}
    if len(kinds) > 1:
        raise EvalError(f"the sweeps vary different noise kinds ({', '.join(sorted(kinds))}); compare one kind")
    out = Path(out)
    if out.suffix in (".png", ".svg", ".md"):
        out = out.with_suffix("")
    if not out.parent.is_dir():
        raise EvalError(f"{out.parent} is not a directory; give --out inside an existing one")
    taken = [p for p in (out.with_suffix(".png"), out.with_suffix(".svg"), out.with_suffix(".md")) if p.exists()]
    if taken:
        raise EvalError(f"{taken[0]} exists; choose another --out or remove it")
    table = markdown(curves)
    paths = plot(curves, out)
    md = out.with_suffix(".md")
    write_text_atomic(md, table)
    return table, [*paths, md]
