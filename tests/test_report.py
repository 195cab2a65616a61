"""`vimagen report`: the static site of an eval run, a sweep, a learning run and a dataset, opened in headless
Chromium (Debian's package, driven by Playwright; skipped only where it is not installed), and the rules every
command keeps: a foreign output refused, a resume that writes only what is missing, one-line errors."""

import json
import shutil
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vimagen.cli import app
from vimagen.report import MARKER

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
NO_ACTION = 'No action <b>here</b> & "there" <script>document.title = "ran"</script>'
POLICY = f'''from vimagen.evaluation.policies.oracle import OraclePolicy


class Mixed(OraclePolicy):
    """The oracle, except that seed 200001 answers text with no action and seed 200002 of rotate raises."""

    def __call__(self, request):
        if request.seed == 200001:
            return {NO_ACTION!r}
        if request.seed == 200002 and request.task == "rotate":
            raise RuntimeError("model fell over")
        return super().__call__(request)


mixed = Mixed()
'''
runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="session")
def eval_run(tmp_path_factory):
    """2 tasks x 3 episodes of L1, `--record full`: 3 successes, 2 parse failures, 1 policy error."""
    folder = tmp_path_factory.mktemp("report-eval")
    (folder / "report_policy.py").write_text(POLICY)
    sys.path.insert(0, str(folder))
    try:
        result = invoke("eval", "--policy", "report_policy:mixed", "--partitions", "L1", "--tasks",
                        "visual_manipulation,rotate", "--episodes", 3, "--record", "full", "--workers", 1,
                        "--out", folder / "run")
    finally:
        sys.path.remove(str(folder))
        sys.modules.pop("report_policy", None)
    assert result.exit_code == 0, result.output
    return folder / "run"


@pytest.fixture(scope="session")
def sweep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("report-sweep") / "sweep"
    result = invoke("sweep", "--policy", "detector-oracle", "--noise-kind", "loc", "--levels", "0,0.5", "--partitions",
                    "L1", "--tasks", "rotate,visual_manipulation", "--episodes", 1, "--workers", 1, "--out", out)
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="session")
def learning_run(eval_run, tmp_path_factory):
    """The files benchmarks/learn.py --work W leaves, written as it writes them: two evaluations (copies of
    eval_run), the trainer's states (log history, the time budget's clock at a checkpoint and at the end) and
    report.json built by learn.py's own functions. A real tiny run takes minutes."""
    work = tmp_path_factory.mktemp("report-learn") / "work"
    for name in ("eval-untrained", "eval-trained"):
        shutil.copytree(eval_run, work / name)
    history = [{"loss": 4.0 - i, "grad_norm": 1.0, "learning_rate": 1e-3, "epoch": i / 4, "step": 50 * i}
               for i in range(1, 5)]
    history += [{"eval_loss": 3.0 - i / 2, "eval_token_accuracy": 0.2 * i, "eval_coord_loss": 3.5 - i / 2,
                 "eval_coord_accuracy": 0.1 * i, "eval_success": 0.25 * (i - 1), "eval_first_parse": 0.5,
                 "eval_pick_distance": float("nan") if i == 1 else 0.3 / i, "eval_pick_near": 0.5,
                 "eval_pick_spread": 0.1, "eval_episodes": 4, "eval_seconds": 2.0, "epoch": i / 2, "step": 100 * i}
                for i in (1, 2)]
    history.sort(key=lambda h: h["step"])

    def state(step, spent, log):
        return {"global_step": step, "log_history": log, "max_steps": 200,
                "stateful_callbacks": {"TimeBudget": {"args": {"minutes": 90.0}, "attributes": {"spent": spent}}}}

    (work / "run" / "checkpoint-100").mkdir(parents=True)
    (work / "run" / "checkpoint-100" / "trainer_state.json").write_text(
        json.dumps(state(100, 60.0, [h for h in history if h["step"] <= 100])))
    (work / "run" / "trainer_state.json").write_text(json.dumps(state(200, 180.0, history)))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from learn import curve, eval_figures
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    args = {"work": str(work), "tasks": "visual_manipulation,rotate", "preset": "tiny", "sets": "d-inbc,obj_loc",
            "episodes_per_task": "2", "batch": "2", "lr": "0.0015", "max_steps": "200", "train_minutes": "90.0",
            "loop_episodes": "2", "device": "cpu"}
    figures = {key: eval_figures(work / f"eval-{key}") for key in ("untrained", "trained")}
    (work / "report.json").write_text(json.dumps({"args": args, **figures, "curve": curve(work / "run"),
                                                  "seconds": {"generate": 10.0, "convert": 5.0, "train": 180.0}},
                                                 indent=2))
    return work


def report(source, out):
    result = invoke("report", source, "--out", out)
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="session")
def sites(eval_run, sweep_run, small_dataset, learning_run, tmp_path_factory):
    root = tmp_path_factory.mktemp("sites")
    for name, source in (("eval", eval_run), ("sweep", sweep_run), ("dataset", small_dataset),
                         ("learn", learning_run)):
        report(source, root / name)
    return root


@pytest.fixture(scope="session")
def browser():
    if not CHROMIUM.exists():
        pytest.skip("Debian's chromium is not installed (apt-get install chromium); .ci/run installs it")
    from playwright.sync_api import sync_playwright  # the test extra's; it drives the browser it is given

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    """A fresh page that records every console error and uncaught exception."""
    context = browser.new_context()
    page = context.new_page()
    page.errors = []
    page.on("console", lambda m: page.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: page.errors.append(str(e)))
    yield page
    context.close()


def open_page(page, path: Path, fragment: str = ""):
    page.goto(path.as_uri() + fragment)
    page.wait_for_load_state("load")


def images_loaded(page) -> list:
    """Every <img> of the page as (src, naturalWidth), once all have loaded or failed."""
    page.wait_for_function("Array.from(document.images).every(i => i.complete)")
    return page.eval_on_selector_all("img", "els => els.map(i => [i.getAttribute('src'), i.naturalWidth])")


def assert_images(page, at_least: int = 1) -> None:
    shown = images_loaded(page)
    assert len(shown) >= at_least and all(width > 0 for _, width in shown), shown


def visible_rows(page) -> int:
    return page.eval_on_selector_all("#episodes tbody tr", "rows => rows.filter(r => !r.hidden).length")


def test_eval_report_lists_every_episode_filters_them_and_shows_the_answer_as_written(sites, page):
    index = sites / "eval" / "index.html"
    open_page(page, index)
    assert visible_rows(page) == 6 and page.inner_text("#shown") == "6"
    assert_images(page, at_least=6)
    page.select_option("select[data-filter=outcome]", "success")
    assert visible_rows(page) == 3 and page.inner_text("#shown") == "3"
    page.select_option("select[data-filter=task]", "rotate")
    assert visible_rows(page) == 1
    page.select_option("select[data-filter=outcome]", "parse failure")
    assert visible_rows(page) == 1
    page.select_option("select[data-filter=task]", "")
    assert visible_rows(page) == 2
    page.select_option("select[data-filter=outcome]", "policy error")
    assert visible_rows(page) == 1 and "model fell over" in page.inner_text("#episodes tbody tr:not([hidden])")
    page.click("table.results a:text('rotate')")  # a task of the table opens its episodes
    page.wait_for_function("document.getElementById('shown').textContent === '3'")
    assert page.input_value("select[data-filter=task]") == "rotate" and page.input_value(
        "select[data-filter=outcome]") == ""
    page.click("#episodes a:text('rotate-L1-0200001')")
    page.wait_for_load_state("load")
    assert page.url.endswith("/episodes/rotate-L1-0200001.html")
    assert page.inner_text("pre.answer") == NO_ACTION  # exactly as written, never run as markup
    assert page.title() == "rotate-L1-0200001" and "no action in the answer" in page.inner_text("dd.parse-error")
    assert_images(page, at_least=4)  # prompt asset (inline and its figure, both views) and the observation
    assert page.errors == []


def test_eval_episode_page_draws_the_parsed_action_and_keeps_the_final_scene(sites, page, eval_run):
    from vimagen.dataset import find_episode, load_episode

    open_page(page, sites / "eval" / "episodes" / "rotate-L1-0200000.html")
    row = load_episode(eval_run, find_episode(eval_run, "rotate", 200_000))
    assert page.inner_text("pre.answer") == row["step_records"][0]["answer"]  # <p>, <b> and all, as written
    text = page.inner_text("body")
    assert "parsed" in text and "pick at (" in text and "turn " in text and "latency" in text
    assert page.locator("#final img").count() == 2  # --record full kept the scene after the last action, both views
    assert_images(page, at_least=6)
    open_page(page, sites / "eval" / "episodes" / "rotate-L1-0200002.html")
    assert "RuntimeError: model fell over" in page.inner_text("dd.policy-error")
    assert page.errors == []


def test_sweep_report_links_each_cell_to_its_level_s_evaluation(sites, page):
    open_page(page, sites / "sweep" / "index.html")
    assert_images(page, at_least=1)  # the plot
    cells = page.locator("table.sweep tbody a")
    assert cells.count() == 3 * 2  # two tasks and the mean, at two levels
    page.click("table.sweep tbody tr:first-child td:nth-child(4) a")  # the first task at loc=0.5
    page.wait_for_load_state("load")
    assert "/loc=0.5/index.html#" in page.url
    page.wait_for_function("document.getElementById('shown').textContent === '1'")
    assert visible_rows(page) == 1
    assert_images(page)
    page.click("#episodes tbody tr:not([hidden]) td:nth-child(2) a")
    page.wait_for_load_state("load")
    assert page.inner_text("pre.answer").startswith("Step 1:")
    assert_images(page, at_least=2)
    assert page.errors == []


def test_dataset_report_counts_tasks_and_draws_each_episode(sites, page, small_dataset):
    open_page(page, sites / "dataset" / "index.html")
    assert visible_rows(page) == 8
    assert_images(page, at_least=8)
    assert "sweep_without_exceeding" in page.inner_text("table.results")
    page.select_option("select[data-filter=task]", "sweep_without_exceeding")
    assert visible_rows(page) == 2 and page.inner_text("#shown") == "2"
    page.click("#episodes tbody tr:not([hidden]) td:nth-child(2) a")
    page.wait_for_load_state("load")
    assert "sweep from (" in page.inner_text("body") and page.locator("pre.answer").count() == 0
    assert "legend-spatula.png" in page.get_attribute("img.legend", "src")
    assert_images(page, at_least=4)
    assert page.errors == []


def test_learning_report_plots_the_curves_and_links_both_evaluations(sites, page):
    open_page(page, sites / "learn" / "index.html")
    assert [src for src, _ in images_loaded(page)] == ["curves-step.png", "curves-minutes.png"]
    assert_images(page, at_least=2)
    text = page.inner_text("body")
    assert "2 of them" in text and "180 s (3.0 min of 90.0)" in text  # the clock at the checkpoint and the end
    assert "2/3" in text and "4/6" in text  # first answers that parse, learn.py's figure
    page.click("a:text('after training (eval-trained)')")
    page.wait_for_load_state("load")
    assert visible_rows(page) == 6
    assert_images(page, at_least=6)
    assert page.errors == []


def test_minutes_follow_the_time_budget_s_clock(learning_run):
    from vimagen.report.learning import read_learning

    run = read_learning(learning_run)
    assert run.clock == [(0, 0.0), (100, 60.0), (200, 180.0)]
    assert run.minutes(50) == pytest.approx(0.5) and run.minutes(150) == pytest.approx(2.0)
    assert [s for s, _ in run.losses] == [50, 100, 150, 200]


def test_a_report_resumes_writing_only_what_is_missing(eval_run, tmp_path):
    out = tmp_path / "site"
    first = report(eval_run, out)
    assert "6 written now" in first.output
    page = out / "episodes" / "rotate-L1-0200001.html"
    kept = out / "episodes" / "rotate-L1-0200000.html"
    stamp = kept.stat().st_mtime_ns
    page.unlink()
    (out / "episodes" / ".visual_manipulation-L1-0200000.html.tmp-99999").write_text("half")  # a killed run's
    again = report(eval_run, out)
    assert "1 written now" in again.output and page.is_file() and kept.stat().st_mtime_ns == stamp
    assert not list(out.rglob(".*.tmp-*"))
    assert NO_ACTION not in page.read_text() and "&lt;script&gt;" in page.read_text()  # escaped in the file


def test_a_report_refuses_an_output_it_did_not_write(eval_run, sweep_run, tmp_path):
    foreign = tmp_path / "mine"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    result = invoke("report", eval_run, "--out", foreign)
    assert result.exit_code == 2 and "did not write" in result.output
    assert len(result.output.strip().splitlines()) == 1 and sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    site = tmp_path / "site"
    report(sweep_run, site)
    other = invoke("report", eval_run, "--out", site)
    assert other.exit_code == 2 and "holds the report of the sweep" in other.output
    assert json.loads((site / MARKER).read_text())["input"] == "sweep"


@pytest.mark.parametrize("source, message", [
    ("missing", "does not exist"),
    ("empty", "is not an evaluation (eval.json), a sweep"),
    ("learn-unfinished", "has no report.json yet"),
    ("conversion", "is a conversion (of `vimagen convert`)"),
])
def test_bad_input_is_one_line_and_leaves_nothing(tmp_path, source, message):
    (tmp_path / "empty").mkdir()
    (tmp_path / "learn-unfinished").mkdir()
    (tmp_path / "learn-unfinished" / "learn.log").write_text("$ vimagen generate\n")
    (tmp_path / "conversion").mkdir()
    (tmp_path / "conversion" / "meta.json").write_text('{"kind": "conversations"}')
    out = tmp_path / "site"
    result = invoke("report", tmp_path / source, "--out", out)
    assert result.exit_code == 2 and message in result.output, result.output
    assert len(result.output.strip().splitlines()) == 1 and not out.exists()


def test_a_report_inside_its_input_is_refused(eval_run):
    result = invoke("report", eval_run, "--out", eval_run / "site")
    assert result.exit_code == 2 and "inside its own input" in result.output
    assert not (eval_run / "site").exists()


def test_a_damaged_frame_is_one_line_and_exit_1(eval_run, tmp_path):
    """As `vimagen show` reports a damaged episode: an observation whose PNG does not decode names its episode."""
    import pyarrow.parquet as pq

    from vimagen.evaluation.records import EVAL_SCHEMA
    from vimagen.recorder import ParquetShardWriter, file_sha256

    run = tmp_path / "run"
    shutil.copytree(eval_run, run)
    shard = run / "rotate-L1-00000.parquet"
    rows = pq.read_table(shard).to_pylist()
    rows[0]["observations"][0]["rgb_front"]["bytes"] = b"not a png"
    with ParquetShardWriter(shard, EVAL_SCHEMA, 8) as writer:
        for row in rows:
            writer.write_row(row)
    meta = json.loads((run / "eval.json").read_text())
    meta["outputs"][shard.name] = {"bytes": shard.stat().st_size, "sha256": file_sha256(shard)}
    (run / "eval.json").write_text(json.dumps(meta))
    result = invoke("report", run, "--out", tmp_path / "site")
    assert result.exit_code == 1 and "episode rotate-L1-0200000 of the input is damaged" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "site" / "episodes" / "rotate-L1-0200000.html").exists()
