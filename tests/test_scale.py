"""Generation at scale: the plan is a pure function of the options, workers/backends/splits change no byte, a run
killed at any moment resumes to exactly the requested episodes, and stats/validate/merge read what was made."""
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import types

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from vimagen.cli import app
from vimagen.dataset import image, iter_episodes
from vimagen.generation.job import Job, dispatch_order, episodes_per_task
from vimagen.generation.manifest import load_manifest
from vimagen.generation.stats import dataset_stats
from vimagen.generation.validate import validate
from vimagen.recorder import SCHEMA, GenerationConfig

runner = CliRunner()
TASKS = "rotate,visual_manipulation"
COMMAND = ["generate", "--tasks", TASKS, "--n", "8", "--unit-size", "2"]


def generate(out, *extra):
    result = runner.invoke(app, [*COMMAND, "--out", str(out), *extra])
    return result


def digests(path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(path.glob("*.parquet"))}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The command's output made by one in-process worker: what every other way of running it must equal."""
    out = tmp_path_factory.mktemp("scale") / "ref"
    result = generate(out, "--workers", "1")
    assert result.exit_code == 0, result.output
    return out


def test_plan_is_a_pure_function_of_the_options():
    assert episodes_per_task(10, ("a", "b", "c")) == {"a": 4, "b": 3, "c": 3}
    job = Job(GenerationConfig(("rotate", "twist", "follow_order"), "train", 23, 0), unit_size=3)
    units = job.all_units()
    assert units == job.all_units() and sum(u.count for u in units) == 23
    assert [u.first_seed for u in units if u.task == "twist"] == [0, 10_000, 20_000]
    parts = [Job(job.config, 3, i, 4).units() for i in range(4)]
    assert sorted((u for part in parts for u in part), key=units.index) == units, "a split covers the plan once"
    assert sorted(dispatch_order(units), key=units.index) == units
    assert Job.from_fingerprint(Job(job.config, 3, 2, 4).fingerprint()) == Job(job.config, 3, 2, 4)


def test_workers_change_no_byte(reference, tmp_path):
    result = generate(tmp_path / "two", "--workers", "2")
    assert result.exit_code == 0, result.output
    assert digests(tmp_path / "two") == digests(reference)
    a, b = load_manifest(reference), load_manifest(tmp_path / "two")
    assert a.job == b.job and a.command == b.command and set(a.units) == set(b.units)


def test_ray_backend_matches_local(reference, tmp_path):
    pytest.importorskip("ray")
    result = generate(tmp_path / "ray", "--backend", "ray", "--workers", "2")
    assert result.exit_code == 0, result.output
    assert digests(tmp_path / "ray") == digests(reference)
    assert validate(tmp_path / "ray") == []


def _wait_for_units(out, proc, at_least: int, timeout: float = 120) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, "the run ended before it could be interrupted"
        try:
            done = len(load_manifest(out).units)
        except ValueError:
            done = 0  # not written yet, or being replaced
        if done >= at_least:
            return done
        time.sleep(0.01)
    raise AssertionError(f"fewer than {at_least} units done after {timeout} s")


def _gone(pgid: int, timeout: float = 20) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False


def test_interrupted_run_resumes_to_exactly_the_requested_episodes(tmp_path, default_sigint):
    out = tmp_path / "killed"
    command = ["generate", "--tasks", TASKS, "--n", "24", "--unit-size", "2"]  # 12 units: room for two stops
    args = [*command, "--workers", "2", "--out", str(out)]
    cli = [sys.executable, "-m", "vimagen.cli", *args]

    # Ctrl-C: the run stops cleanly, no temporary shard, no worker left, and says how to resume.
    proc = subprocess.Popen(cli, start_new_session=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, preexec_fn=default_sigint)
    try:
        _wait_for_units(out, proc, 2)
        os.kill(proc.pid, signal.SIGINT)
        output, _ = proc.communicate(timeout=60)
        assert proc.returncode == 130 and "run the same command again to resume" in output, output
        assert _gone(proc.pid), "workers outlived the interrupted run"
        assert not list(out.glob(".*.tmp-*"))
        after_int = len(load_manifest(out).units)

        # kill -9 of the main process only: its workers die with it; what is on disk stays resumable.
        proc = subprocess.Popen(cli, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        done = _wait_for_units(out, proc, after_int + 2)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert _gone(proc.pid), "workers outlived their killed parent"
        assert done < 12, "the run finished before the kill"
    finally:
        if proc.poll() is None:
            proc.kill()
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass

    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    manifest = load_manifest(out)
    assert manifest.complete and manifest.episodes == 24
    rows = list(iter_episodes(out, columns=["episode_id", "observations"]))
    ids = [r["episode_id"] for r in rows]
    assert len(ids) == 24 and len(set(ids)) == 24
    for row in rows:  # every shard reads back and its images decode
        assert image(row["observations"][-1]["rgb_top"]).shape == (128, 256, 3)
    assert not list(out.glob(".*.tmp-*")) and validate(out) == []

    clean = tmp_path / "clean"
    result = runner.invoke(app, [*command, "--workers", "1", "--out", str(clean)])
    assert result.exit_code == 0, result.output
    assert digests(out) == digests(clean), "the resumed output is the uninterrupted one, byte for byte"


def test_same_options_resume_other_options_are_refused(reference, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(reference, out)
    before = digests(out)
    result = generate(out)
    assert result.exit_code == 0 and "nothing to do" in result.output, result.output
    assert digests(out) == before

    result = runner.invoke(app, ["generate", "--tasks", TASKS, "--n", "9", "--unit-size", "2", "--out", str(out)])
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert "other options (n: 8 -> 9)" in lines[0] and "--overwrite" in lines[0]
    assert digests(out) == before

    result = runner.invoke(app, ["generate", "--tasks", "rotate", "--n", "1", "--out", str(out), "--overwrite"])
    assert result.exit_code == 0, result.output
    assert sorted(digests(out)) == ["rotate-train-00000.parquet"] and load_manifest(out).episodes == 1

    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    result = generate(foreign, "--overwrite")
    assert result.exit_code == 2 and "not a vimagen dataset" in result.output
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


def test_split_over_machines_merges_into_the_single_run(reference, tmp_path):
    parts = []
    for i in range(3):
        parts.append(tmp_path / f"part{i}")
        result = generate(parts[-1], "--workers", "1", "--shard-index", str(i), "--num-shards", "3")
        assert result.exit_code == 0, result.output
    assert sum(len(digests(p)) for p in parts) == len(digests(reference))

    for inputs, message in [(parts[:2], "shard index 2 of 3 is missing"),
                            ([parts[0], parts[0], parts[1], parts[2]], "are both shard 0"),
                            ([*parts, reference], "is one of 1 shards")]:
        result = runner.invoke(app, ["merge", str(tmp_path / "bad"), *map(str, inputs)])
        assert result.exit_code == 2 and message in result.output, result.output
        assert not (tmp_path / "bad").exists()

    merged = tmp_path / "merged"
    result = runner.invoke(app, ["merge", str(merged), *map(str, parts)])
    assert result.exit_code == 0, result.output
    assert digests(merged) == digests(reference)
    m, ref = load_manifest(merged), load_manifest(reference)
    assert m.job == ref.job and m.command == ref.command and m.complete
    assert validate(merged) == []

    other = tmp_path / "other"
    assert runner.invoke(app, ["generate", "--tasks", "rotate", "--n", "2", "--num-shards", "3", "--shard-index",
                               "0", "--workers", "1", "--out", str(other)]).exit_code == 0
    result = runner.invoke(app, ["merge", str(tmp_path / "bad"), str(other), str(parts[1]), str(parts[2])])
    assert result.exit_code == 2 and "comes from another command" in result.output


def test_stats_and_card_count_what_the_shards_hold(reference):
    stats = dataset_stats(reference)
    total = stats.total()
    manifest = load_manifest(reference)
    assert [(g.task, g.partition, g.episodes) for g in stats.groups] == [("rotate", "train", 4),
                                                                          ("visual_manipulation", "train", 4)]
    assert total.actions == manifest.actions and total.seeds_tried == sum(u.seeds_tried for u in
                                                                           manifest.units.values())
    assert total.bytes == sum(p.stat().st_size for p in reference.glob("*.parquet"))
    result = runner.invoke(app, ["stats", str(reference)])
    assert result.exit_code == 0 and "visual_manipulation" in result.output and manifest.command in result.output
    card = (reference / "README.md").read_text()
    assert manifest.command in card and "| rotate | train | 4 |" in card
    meta = json.loads((reference / "meta.json").read_text())
    assert meta["kind"] == "episodes" and meta["episodes"] == 8 and meta["command"] == manifest.command


def test_validate_names_each_problem(reference, tmp_path):
    out = tmp_path / "damaged"
    shutil.copytree(reference, out)
    assert runner.invoke(app, ["validate", str(out)]).exit_code == 0

    shard = out / "rotate-train-00000.parquet"
    rows = pq.read_table(shard).to_pylist()
    rows[0]["observations"] = rows[0]["observations"][:-1]
    rows[0]["actions"][0]["pose1_position"] = [0.9, 0.0]
    rows[1]["observations"][0]["rgb_front"]["bytes"] = b"not a png"
    pq.write_table(pa.Table.from_pylist(rows, schema=SCHEMA), shard)
    (out / "visual_manipulation-train-00001.parquet").unlink()
    shutil.copy(out / "rotate-train-00001.parquet", out / "rotate-train-00007.parquet")
    (out / ".rotate-train-00002.parquet.tmp-123").write_bytes(b"")

    problems = validate(out)
    expected = ["1 observations for 1 actions", "pose1_position (0.900, 0.000) is outside the workspace",
                "observation 0 rgb_front does not decode",
                "visual_manipulation-train-00001.parquet: listed in manifest.json but missing",
                "rotate-train-00007.parquet: not listed in manifest.json", "also in rotate-train-00001.parquet",
                "bytes, manifest.json says", ".rotate-train-00002.parquet.tmp-123: temporary file"]
    for text in expected:
        assert any(text in p for p in problems), (text, problems)
    result = runner.invoke(app, ["validate", str(out)])
    assert result.exit_code == 1 and f"{len(problems)} problems" in result.output
    assert "outside the workspace" in result.output


def test_validate_hands_conversation_datasets_to_the_converters(tmp_path, monkeypatch):
    (tmp_path / "meta.json").write_text(json.dumps({"kind": "conversations"}))
    seen = []
    fake = types.ModuleType("converters.validate")
    fake.validate_converted = lambda path: seen.append(path) or [f"{path.name}: a turn has no image"]
    package = types.ModuleType("converters")
    package.__path__ = []
    package.validate = fake
    monkeypatch.setitem(sys.modules, "converters", package)
    monkeypatch.setitem(sys.modules, "converters.validate", fake)
    assert validate(tmp_path) == [f"{tmp_path.name}: a turn has no image"] and seen == [tmp_path]


@pytest.mark.parametrize("extra, message", [
    (["--workers", "0"], "--workers must be at least 1"),
    (["--shard-index", "2", "--num-shards", "2"], "--shard-index must be in 0..1"),
    (["--ray-address", "auto"], "--ray-address needs --backend ray"),
    (["--unit-size", "0"], "--unit-size must be between 1 and"),
    (["--backend", "dask"], "unknown backend 'dask'"),
])
def test_bad_scale_options_are_one_line_errors(extra, message, tmp_path):
    result = generate(tmp_path / "out", *extra)
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert result.exit_code == 2 and len(lines) == 1 and message in lines[0], result.output
    assert not (tmp_path / "out").exists()
