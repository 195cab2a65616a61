"""A robustness sweep: the same evaluation at several levels of one noise kind, as LiteVLP's robustness figure.

Each level is one evaluation (run.py) in `OUT/<kind>=<level>/`, resumable on its own; `sweep.json` holds the
sweep's options. The results are written as a tidy table (`sweep.csv`, `sweep.md`: partition, task, noise, level,
success, drop in points against the lowest level, which is 0 in the usual grid) and a plot (`sweep.png`: mean
success over tasks against the level, one line per partition).
"""
from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from detectors import check_level
from detectors.noise import check_kind
from vimagen.evaluation.run import EvalConfig, EvalError, EvalRun, run_eval
from vimagen.evaluation.summary import Summary, summarise
from vimagen.recorder import write_json_atomic

SWEEP_META = "sweep.json"
COLUMNS = ("partition", "task", "noise", "level", "episodes", "success", "drop")


def parse_levels(spec: str, kind: str) -> tuple[float, ...]:
    """"0,0.2,0.5,0.8" -> sorted levels. Raises EvalError for a bad, negative or repeated level."""
    check_kind(kind)
    levels = []
    for part in spec.split(","):
        if not part.strip():
            continue
        try:
            level = float(part)
        except ValueError:
            raise EvalError(f"--levels: {part.strip()!r} is not a number") from None
        levels.append(check_level(kind, level))
    if not levels:
        raise EvalError("--levels is empty; give a comma list such as 0,0.2,0.5,0.8")
    if len(set(levels)) != len(levels):
        raise EvalError("--levels names a level twice")
    return tuple(sorted(levels))


def cell_config(base: EvalConfig, kind: str, level: float) -> EvalConfig:
    return replace(base, noise=base.noise_spec().with_level(kind, level).text())


def cell_dir(out: Path, kind: str, level: float) -> Path:
    return Path(out) / f"{kind}={level:g}"


@dataclass
class SweepResult:
    kind: str
    levels: tuple[float, ...]
    summaries: dict[float, Summary]
    runs: dict[float, EvalRun]

    def rows(self) -> list[dict]:
        """The tidy table: one row per (partition, task, level), then each partition's mean over tasks."""
        base_level = self.levels[0]
        base = self.summaries[base_level]
        rows = []
        for level in self.levels:
            s = self.summaries[level]
            for r in s.results:
                ref = base.get(r.partition, r.task)
                rows.append(self._row(r.partition, r.task, s, level, r.episodes, r.success,
                                      None if ref is None else ref.success - r.success))
            for p in s.partitions():
                n = sum(r.episodes for r in s.results if r.partition == p)
                rows.append(self._row(p, "mean", s, level, n, s.mean(p), base.mean(p) - s.mean(p)))
        return rows

    def _row(self, partition, task, s: Summary, level, episodes, success, drop) -> dict:
        return {"partition": partition, "task": task, "noise": s.config.get("noise") or "none", "level": level,
                "episodes": episodes, "success": round(success, 2), "drop": None if drop is None else round(drop, 2)}


def check_sweep_output(out: Path, meta: dict) -> None:
    path = out / SWEEP_META
    if out.exists() and not out.is_dir():
        raise EvalError(f"--out {out} is a file; give a directory")
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            raise EvalError(f"{path} is not valid JSON; remove the directory and run the sweep again") from None
        if old != meta:
            raise EvalError(f"output {out} holds a sweep with other options; choose another --out or remove it")
    elif out.is_dir() and any(out.iterdir()):
        raise EvalError(f"output {out} already exists and is not a sweep; choose another --out")


def run_sweep(out: str | Path, base: EvalConfig, kind: str, levels: tuple[float, ...], workers: int = 1,
              policy_options: dict | None = None,
              on_cell: Callable[[float], Callable] | None = None) -> SweepResult:
    """Run (or finish) every level of the sweep into `out` and write sweep.csv, sweep.md and sweep.png."""
    out = Path(out)
    check_kind(kind)
    if any(k == kind for k, _ in base.noise_spec().levels):
        raise EvalError(f"--noise already sets {kind}, which the sweep varies; leave it out of --noise")
    meta = {"kind": "sweep", "noise_kind": kind, "levels": list(levels), "base": base.to_dict()}
    check_sweep_output(out, meta)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / SWEEP_META, meta)
    summaries, runs = {}, {}
    for level in levels:
        config = cell_config(base, kind, level)
        hooks = on_cell(level) if on_cell is not None else {}
        run = run_eval(cell_dir(out, kind, level), config, workers, policy_options, **hooks)
        runs[level] = run
        summaries[level] = summarise(run.rows, config)
    result = SweepResult(kind, levels, summaries, runs)
    write_tables(out, result)
    plot(out / "sweep.png", result)
    return result


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def markdown(result: SweepResult) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|---|---|---|" + "---:|" * (len(COLUMNS) - 3)]
    for r in result.rows():
        cells = [r["partition"], f"**{r['task']}**" if r["task"] == "mean" else r["task"], r["noise"],
                 f"{r['level']:g}", str(r["episodes"]), f"{r['success']:.1f}",
                 "" if r["drop"] is None else f"{r['drop']:+.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_tables(out: Path, result: SweepResult) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in result.rows():
        writer.writerow({**r, "drop": "" if r["drop"] is None else r["drop"]})
    _atomic_text(out / "sweep.csv", buf.getvalue())
    _atomic_text(out / "sweep.md", markdown(result))


def plot(path: Path, result: SweepResult) -> None:
    """Mean success over tasks against the noise level, one line per partition (LiteVLP's robustness figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.0, 3.6), dpi=120)
    partitions = result.summaries[result.levels[0]].partitions()
    for p in partitions:
        ax.plot(result.levels, [result.summaries[level].mean(p) for level in result.levels], marker="o", label=p)
    policy = result.summaries[result.levels[0]].config.get("policy")
    ax.set_xlabel(f"{result.kind} noise level")
    ax.set_ylabel("success (%), mean over tasks")
    ax.set_ylim(0, 102)
    ax.set_xticks(result.levels)
    ax.set_title(f"{policy}: success vs {result.kind} noise", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png")
    plt.close(fig)
    tmp.replace(path)
