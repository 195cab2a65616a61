"""`vimagen sweep`: the grid of noise levels, its tidy table and plot, resume and bad input."""
import csv
import json

from typer.testing import CliRunner

from vimagen.cli import app

runner = CliRunner()
ARGS = ["sweep", "--policy", "detector-oracle", "--noise-kind", "loc", "--levels", "0.8,0", "--partitions", "L1,L4",
        "--tasks", "visual_manipulation,rotate,same_texture", "--episodes", "1", "--workers", "1"]


def test_sweep_writes_table_and_plot_and_resumes(tmp_path):
    out = tmp_path / "sweep"
    result = runner.invoke(app, [*ARGS, "--out", str(out)])
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    assert list(rows[0]) == ["partition", "task", "noise", "level", "episodes", "successes", "success", "ci95_low",
                             "ci95_high", "drop"]
    cells = {(r["partition"], r["task"], float(r["level"])): r for r in rows}
    assert len(rows) == 2 * (3 + 2)  # two levels x (three tasks + one mean per partition)
    assert cells[("L1", "mean", 0.0)]["noise"] == "loc=0" and cells[("L1", "mean", 0.0)]["drop"] == "0.0"
    # with exact boxes the detector-oracle answers like the oracle: every episode succeeds
    assert all(float(r["success"]) == 100.0 for r in rows if float(r["level"]) == 0)
    r = cells[("L1", "rotate", 0.8)]
    assert float(r["drop"]) == 100.0 - float(r["success"])
    assert (out / "sweep.png").read_bytes()[:4] == b"\x89PNG"
    assert b"<svg" in (out / "sweep.svg").read_bytes()[:400]
    assert "| L4 | **mean** | loc=0.8 |" in (out / "sweep.md").read_text()
    assert json.loads((out / "loc=0.8" / "eval.json").read_text())["config"]["noise"] == "loc=0.8"
    shard = next((out / "loc=0").glob("*.parquet"))
    before = shard.stat().st_mtime_ns
    again = runner.invoke(app, [*ARGS, "--out", str(out)])
    assert again.exit_code == 0 and shard.stat().st_mtime_ns == before
    other = runner.invoke(app, [*ARGS[:-4], "--episodes", "2", "--workers", "1", "--out", str(out)])
    assert other.exit_code == 2 and "other options" in other.output and "base.episodes: 1 -> 2" in other.output
    other = runner.invoke(app, [*ARGS, "--record", "full", "--out", str(out)])
    assert other.exit_code == 2 and "base.record: policy -> full" in other.output
    meta = json.loads((out / "sweep.json").read_text())
    del meta["base"]["record"]  # a sweep made before --record: it recorded everything
    (out / "sweep.json").write_text(json.dumps(meta))
    other = runner.invoke(app, [*ARGS, "--out", str(out)])
    assert other.exit_code == 2 and "base.record: full -> policy" in other.output


def test_sweep_bad_input(tmp_path):
    out = tmp_path / "bad"
    for args, match in [(["--levels", "0,-0.2"], ">= 0"), (["--noise-kind", "blur"], "unknown noise kind 'blur'"),
                        (["--noise", "loc=0.1"], "--noise already sets loc"), (["--levels", "0,0"], "twice"),
                        (["--levels", "0,x"], "not a number")]:
        result = runner.invoke(app, ["sweep", "--policy", "detector-oracle", "--partitions", "L1", "--tasks", "rotate",
                                     "--episodes", "1", *args, "--out", str(out)])
        assert result.exit_code == 2 and match in result.output, (args, result.output)
        assert not out.exists()


def test_wilson_is_exact_at_the_ends_and_a_zero_percent_curve_plots(tmp_path):
    """A policy at 0 % (or 100 %) of n: the interval's end is the rate itself, never a float residue beside it, so
    the plot's error bars are never negative (compare-sweeps of a weak learned policy once died on that)."""
    from vimagen.evaluation.compare import Curve, CurvePoint, plot
    from vimagen.evaluation.summary import wilson

    for n in range(1, 300):
        assert wilson(0, n)[0] == 0.0 and wilson(n, n)[1] == 100.0
        assert all(wilson(k, n)[0] <= 100 * k / n <= wilson(k, n)[1] for k in range(n + 1))
    curves = [Curve("weak", "loc", "L1", (CurvePoint(0.0, 80, 0), CurvePoint(0.5, 80, 6))),
              Curve("perfect", "loc", "L1", (CurvePoint(0.0, 80, 80), CurvePoint(0.5, 80, 46)))]
    written = plot(curves, tmp_path / "cmp")
    assert sorted(p.suffix for p in written) == [".png", ".svg"]
