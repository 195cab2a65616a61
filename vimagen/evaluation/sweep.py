"""A robustness sweep: the same evaluation at several levels of one noise kind, as LiteVLP's robustness figure.

Each level is one evaluation (run.py) in `OUT/<kind>=<level>/`, resumable on its own; `sweep.json` holds the
sweep's options. The results are written as a tidy table (`sweep.csv`, `sweep.md`: partition, task, noise, level,
n episodes, successes, success % with its Wilson 95 % interval, drop = points lost against the lowest level, which
is 0 in the usual grid: positive when success fell, everywhere, the console included) and a plot (`sweep.png` and
`sweep.svg`: mean success over tasks against the level, one line per partition, with the intervals as error bars).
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
from vimagen.evaluation.run import EvalConfig, EvalError, EvalRun, as_recorded, backend_session, run_eval
from vimagen.evaluation.summary import Summary, summarise, wilson
from vimagen.writers import atomic_path, write_json_atomic, write_text_atomic

SWEEP_META = "sweep.json"
COLUMNS = ("partition", "task", "noise", "level", "episodes", "successes", "success", "ci95_low", "ci95_high", "drop")


def parse_levels(spec: str, kind: str) -> tuple[float, ...]:
    """"0,0.2,0.5,0.8" -> sorted levels. Raises EvalError for a bad, negative or repeated level."""
    check_kind(kind)
    levels = []
    parts = spec.split(",")
    if spec.strip() and not all(p.strip() for p in parts):
        raise EvalError(f"--levels {spec!r} has an empty item; write numbers separated by single commas")
    for part in parts:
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
    return replace(base, noise=base.noise.with_level(kind, level))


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
                rows.append(self._row(r.partition, r.task, s, level, r.episodes, r.successes, r.success,
                                      None if ref is None else drop(ref.success, r.success)))
            for p in s.partitions():
                k, n = s.pooled(p)
                rows.append(self._row(p, "mean", s, level, n, k, s.mean(p), drop(base.mean(p), s.mean(p))))
        return rows

    def _row(self, partition, task, s: Summary, level, episodes, successes, success, drop) -> dict:
        low, high = wilson(successes, episodes)
        return {"partition": partition, "task": task, "noise": s.config.get("noise") or "none", "level": level,
                "episodes": episodes, "successes": successes, "success": round(success, 2),
                "ci95_low": round(low, 2), "ci95_high": round(high, 2),
                "drop": None if drop is None else round(drop, 2)}


def drop(base: float, success: float) -> float:
    """Points of success lost against the lowest level: positive when success fell (the one sign everywhere)."""
    return base - success


def drop_text(value: float | None) -> str:
    return "" if value is None else f"{value:+.1f}"


def check_sweep_output(out: Path, meta: dict) -> None:
    path = out / SWEEP_META
    if out.exists() and not out.is_dir():
        raise EvalError(f"--out {out} is a file; give a directory")
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            raise EvalError(f"{path} is not valid JSON; remove the directory and run the sweep again") from None
        started = [p for p in out.iterdir() if p.is_dir()]  # a cell's evaluation directory
        if isinstance(old, dict) and isinstance(old.get("base"), dict):
            old["base"] = as_recorded(old["base"])
        if old != meta and started:
            from vimagen.generation.manifest import differences

            why = "; ".join(differences(old if isinstance(old, dict) else {}, meta))
            raise EvalError(f"output {out} holds a sweep with other options ({why}); choose another --out or "
                            "remove it")
    elif out.is_dir() and any(out.iterdir()):
        raise EvalError(f"output {out} already exists and is not a sweep; choose another --out")


def run_sweep(out: str | Path, base: EvalConfig, kind: str, levels: tuple[float, ...], workers: int = 1,
              policy_options: dict | None = None,
              on_cell: Callable[[float], Callable] | None = None, backend: str = "local",
              ray_address: str | None = None) -> SweepResult:
    """Run (or finish) every level of the sweep into `out` and write sweep.csv, sweep.md and sweep.png. With
    `backend` "ray" one Ray (at `ray_address`, else a local one of `workers` CPUs) runs every cell's units."""
    out = Path(out)
    check_kind(kind)
    if any(k == kind for k, _ in base.noise.levels):
        raise EvalError(f"--noise already sets {kind}, which the sweep varies; leave it out of --noise")
    meta = {"kind": "sweep", "noise_kind": kind, "levels": list(levels), "base": base.to_dict()}
    check_sweep_output(out, meta)
    from vimagen.evaluation.policies import check_policy

    check_policy(base.policy, **{"model": base.model, **(policy_options or {})})  # before sweep.json is written
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / SWEEP_META, meta)
    summaries, runs = {}, {}
    with backend_session(backend, ray_address, workers):
        for level in levels:
            config = cell_config(base, kind, level)
            hooks = on_cell(level) if on_cell is not None else {}
            run = run_eval(cell_dir(out, kind, level), config, workers, policy_options, **hooks, backend=backend,
                           ray_address=ray_address)
            runs[level] = run
            summaries[level] = summarise(run.rows, config)
    result = SweepResult(kind, levels, summaries, runs)
    write_tables(out, result)
    plot(out / "sweep.png", result)
    plot(out / "sweep.svg", result)
    return result


def markdown(result: SweepResult) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|---|---|---|" + "---:|" * (len(COLUMNS) - 3)]
    note = ("\nsuccess in %; ci95_low / ci95_high: its Wilson 95 % interval over the n = episodes of the row; "
            "drop: points lost against the lowest level (positive when success fell).\n")
    for r in result.rows():
        cells = [r["partition"], f"**{r['task']}**" if r["task"] == "mean" else r["task"], r["noise"],
                 f"{r['level']:g}", str(r["episodes"]), str(r["successes"]), f"{r['success']:.1f}",
                 f"{r['ci95_low']:.1f}", f"{r['ci95_high']:.1f}", drop_text(r["drop"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + note


def write_tables(out: Path, result: SweepResult) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for r in result.rows():
        writer.writerow({**r, "drop": "" if r["drop"] is None else r["drop"]})
    write_text_atomic(out / "sweep.csv", buf.getvalue())
    write_text_atomic(out / "sweep.md", markdown(result))


def plot(path: Path, result: SweepResult) -> None:
    """Mean success over tasks against the noise level, one line per partition (LiteVLP's robustness figure), with
    each point's Wilson 95 % interval as its error bar; PNG or SVG by `path`'s suffix."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.6), dpi=200)
    partitions = result.summaries[result.levels[0]].partitions()
    span = (result.levels[-1] - result.levels[0]) or 1.0
    for i, p in enumerate(partitions):  # a small sideways offset per partition keeps overlapping bars apart
        xs = [level + (i - (len(partitions) - 1) / 2) * 0.012 * span for level in result.levels]
        means = [result.summaries[level].mean(p) for level in result.levels]
        cis = [result.summaries[level].mean_ci95(p) for level in result.levels]
        n = result.summaries[result.levels[0]].pooled(p)[1]
        ax.errorbar(xs, means, yerr=[[m - lo for m, (lo, _) in zip(means, cis)],
                                     [hi - m for m, (_, hi) in zip(means, cis)]],
                    marker="o", capsize=3, label=f"{p} (n={n})")
    policy = result.summaries[result.levels[0]].config.get("policy")
    ax.set_xlabel(f"{result.kind} noise level")
    ax.set_ylabel("success (%), mean over tasks; bars: Wilson 95 %")
    ax.set_ylim(0, 102)
    ax.set_xticks(result.levels)
    ax.set_title(f"{policy}: success vs {result.kind} noise", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix.lstrip("."))
    plt.close(fig)
