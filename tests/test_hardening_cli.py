"""Issue 11, items 7-16: every bad input is one line on stderr and a non-zero exit, nothing half-written; and what a
user expects of the command line (progress in logs, cards that load, a compressed VIMA export, --version ...).

Storage faults are simulated without mounts (tests may run as root, which ignores permissions): /proc refuses new
files, a path under a regular file cannot be made, and monkeypatched os functions raise ENOSPC or EROFS.
"""
from __future__ import annotations

import errno
import fcntl
import io
import json
import os
import pickle
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vimagen.cli import app

runner = CliRunner()
TASKS = "rotate,visual_manipulation"


def invoke(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def one_line(result, code: int, *words: str) -> str:
    """The command failed with `code` and said so in exactly one stderr line holding `words`."""
    assert result.exit_code == code, (result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output and "libpng" not in result.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def listing(path: Path) -> dict[str, int]:
    """Every file under `path` with its size: to show a directory was left as it was."""
    return {str(p.relative_to(path)): p.stat().st_size for p in sorted(path.rglob("*")) if p.is_file()}


def no_temporaries(path: Path) -> None:
    assert not [p for p in path.rglob("*") if ".tmp" in p.name], listing(path)


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("h") / "ds"
    result = invoke("generate", "--tasks", TASKS, "--n", 2, "--workers", 1, "--out", out)
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def conv(ds, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("h") / "conv"
    result = invoke("convert", ds, "--format", "d-inbc", "--workers", 1, "--out", out, "--export", "llara")
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture
def afile(tmp_path) -> Path:
    path = tmp_path / "afile"
    path.write_text("a user's file\n")
    return path


def _flip_inside_an_observation(data: bytearray) -> bytearray:
    """`data` with bytes flipped inside the first observation image whose damage Parquet itself does not see."""
    import io

    import cv2
    import numpy as np
    import pyarrow.parquet as pq

    start = 0
    while (at := data.find(b"IDAT", start)) >= 0:
        flipped = bytearray(data)
        for i in range(at + 8, at + 408, 7):
            flipped[i] ^= 0xFF
        start = at + 4
        try:
            row = pq.read_table(io.BytesIO(bytes(flipped))).slice(0, 1).to_pylist()[0]
        except Exception:  # the flip hit Parquet's own structure: try the next image
            continue
        cells = [cell for obs in row["observations"] for key, cell in obs.items() if key.startswith("rgb_")]
        if any(cv2.imdecode(np.frombuffer(c["bytes"], np.uint8), cv2.IMREAD_UNCHANGED) is None for c in cells):
            return flipped
    raise AssertionError("no observation image to damage in the shard")


def damaged_copy(ds: Path, dest: Path, how: str) -> Path:
    """A copy of `ds` whose first shard is truncated or has bytes flipped in the middle (same size)."""
    dest.mkdir()
    for p in ds.iterdir():
        (dest / p.name).write_bytes(p.read_bytes())
    shard = sorted(dest.glob("*.parquet"))[0]
    data = bytearray(shard.read_bytes())
    if how == "truncated":
        data = data[: len(data) // 2]
    else:  # inside an observation's compressed pixels: the Parquet page still reads, the PNG does not decode
        data = _flip_inside_an_observation(data)
    shard.write_bytes(bytes(data))
    return dest


# ------------------------------------------------------------------------------ 7. unusable output paths
@pytest.mark.parametrize("where", ["under_a_file", "proc"])
@pytest.mark.parametrize("command", ["generate", "convert", "export-vima", "export-llara", "show"])
def test_unusable_out_is_one_line(command, where, ds, conv, afile, tmp_path):
    out = afile / "x" if where == "under_a_file" else Path("/proc/vimagen-test-out")
    if command == "show":
        out = out.with_suffix(".png")
    args = {
        "generate": ["generate", "--tasks", "rotate", "--n", 1, "--workers", 1],
        "convert": ["convert", ds, "--format", "inbc", "--workers", 1],
        "export-vima": ["export", ds, "--format", "vima"],
        "export-llara": ["export", conv, "--format", "llara"],
        "show": ["show", ds],
    }[command]
    before = listing(tmp_path)
    result = invoke(*args, "--out", out)
    line = one_line(result, 2 if where == "under_a_file" else 1, "--out" if where == "under_a_file" else str(out))
    assert "choose another --out" in line
    assert listing(tmp_path) == before
    assert not Path(out).exists()


def read_only(monkeypatch, root: Path, code: int = errno.EROFS) -> None:
    """Make every write under `root` fail with `code` (EROFS: read-only storage, EACCES: not ours to write)."""
    root = str(root.resolve())

    def under(path) -> bool:
        try:
            return str(Path(os.fsdecode(path)).resolve()).startswith(root)
        except TypeError:  # a file descriptor
            return False

    def refuse(name, real, writes=lambda *a, **k: True):
        def guarded(path, *args, **kwargs):
            if under(path) and writes(*args, **kwargs):
                raise OSError(code, os.strerror(code), os.fsdecode(path))
            return real(path, *args, **kwargs)

        return guarded

    def writing(mode="r", *args, **kwargs):
        return any(c in mode for c in "wax+")

    real_open = io.open
    monkeypatch.setattr(io, "open", refuse("open", real_open, writing))
    monkeypatch.setattr("builtins.open", io.open)
    for name in ("replace", "rename", "unlink", "mkdir", "rmdir"):
        monkeypatch.setattr(os, name, refuse(name, getattr(os, name)))


# The fix is issue11-data's (generate and the manifest write nothing that would not change); drop the marker
# once that branch is merged.
def test_resuming_a_finished_dataset_on_read_only_storage_writes_nothing(ds, monkeypatch):
    before = listing(ds)
    read_only(monkeypatch, ds)
    result = invoke("generate", "--tasks", TASKS, "--n", 2, "--workers", 1, "--out", ds)
    assert result.exit_code == 0, result.output
    assert "already complete" in result.stdout and listing(ds) == before


@pytest.mark.parametrize("code, words", [(errno.EROFS, "read-only"), (errno.EACCES, "permission denied")])
def test_generating_into_read_only_or_unwritable_storage_is_one_line(code, words, tmp_path, monkeypatch):
    out = tmp_path / "ro"
    out.mkdir()
    read_only(monkeypatch, out, code)
    line = one_line(invoke("generate", "--tasks", "rotate", "--n", 1, "--workers", 1, "--out", out), 1)
    assert words in line and str(out) in line and "choose another --out" in line
    assert listing(out) == {}


def test_a_message_with_brackets_is_printed_as_it_is(tmp_path):
    line = one_line(invoke("generate", "--tasks", "[rotate]", "--n", 1, "--out", tmp_path / "g"), 2)
    assert "'[rotate]'" in line


@pytest.fixture
def disk_full_after(disk_full):
    """`disk_full_after(monkeypatch, n_ok)`: os.fsync (every shard's last step before its rename) fails with ENOSPC
    after `n_ok` calls."""

    def patch(monkeypatch, n_ok: int) -> None:
        real, calls = os.fsync, []

        def fsync(fd):
            calls.append(fd)
            return disk_full() if len(calls) > n_ok else real(fd)

        monkeypatch.setattr(os, "fsync", fsync)

    return patch


@pytest.mark.parametrize("n_ok", [0, 1], ids=["generate", "resume"])
def test_disk_full_in_generate_is_one_line_and_resumes(n_ok, disk_full_after, tmp_path, monkeypatch):
    out = tmp_path / "full"
    args = ["generate", "--tasks", "rotate", "--n", 3, "--unit-size", 1, "--workers", 1, "--out", out]
    if n_ok:  # a first run that stops (disk full) after one shard, then the resume meets a full disk again
        with monkeypatch.context() as m:
            disk_full_after(m, 1)
            one_line(invoke(*args), 1)
    with monkeypatch.context() as m:
        disk_full_after(m, 0)
        line = one_line(invoke(*args), 1, "no space left", str(out), "run the same command again to resume")
    assert line.startswith("error:")
    no_temporaries(out)
    result = invoke(*args)
    assert result.exit_code == 0 and "3 episodes" in result.stdout, result.output


def test_disk_full_in_convert_is_one_line_and_resumes(ds, disk_full_after, tmp_path, monkeypatch):
    out = tmp_path / "conv"
    with monkeypatch.context() as m:
        disk_full_after(m, 1)
        one_line(invoke("convert", ds, "--format", "inbc", "--workers", 1, "--out", out), 1, "no space left",
                 str(out))
    no_temporaries(out)
    result = invoke("convert", ds, "--format", "inbc", "--workers", 1, "--out", out)
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("command", ["eval", "sweep"])
def test_disk_full_in_eval_and_sweep_is_one_line_and_resumes(command, disk_full_after, tmp_path, monkeypatch):
    out = tmp_path / command
    args = [command, "--policy", "oracle", "--partitions", "L1", "--tasks", "rotate", "--workers", 1, "--out", out]
    args += ["--episodes", 2] if command == "eval" else ["--episodes", 1, "--levels", "0,0.5"]
    with monkeypatch.context() as m:
        disk_full_after(m, 0)
        one_line(invoke(*args), 1, "no space left")
    no_temporaries(out)
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    no_temporaries(out)


@pytest.mark.parametrize("target", ["vima", "llara"])
def test_disk_full_in_export_is_one_line_and_leaves_nothing(target, disk_full, ds, conv, tmp_path, monkeypatch):
    import converters.export
    import converters.vima_export

    monkeypatch.setattr(converters.export, "write_file", disk_full)
    monkeypatch.setattr(converters.vima_export._Sink, "write", disk_full)
    before = listing(tmp_path)
    source = ds if target == "vima" else conv
    out = tmp_path / "exp"
    one_line(invoke("export", source, "--format", target, "--out", out), 1, "no space left", str(out))
    assert listing(tmp_path) == before and not out.exists()


# ------------------------------------------------------------------------ 7./8. options checked before writing
@pytest.mark.parametrize("args, words", [
    (["--seed", -1], ["--seed must be >= 0"]),
    (["--seed", 2 ** 63], ["--seed must be at most"]),
    (["--seed", 2 ** 63 - 10], ["--seed must be at most", "int64"]),
    (["--n", 0], ["--n must be at least 1"]),
    (["--workers", 0], ["--workers must be at least 1"]),
    (["--unit-size", 0], ["--unit-size"]),
    (["--partition", "L9"], ["L9"]),
    (["--tasks", "nope"], ["nope"]),
], ids=["seed-1", "seed2^63", "seed-near-max", "n0", "workers0", "unit0", "partition", "task"])
def test_bad_generate_options_write_nothing_and_the_fix_runs(args, words, tmp_path):
    out = tmp_path / "g"
    one_line(invoke("generate", "--tasks", "rotate", "--n", 1, "--workers", 1, *args, "--out", out), 2, *words)
    assert not out.exists()  # no manifest that would refuse the corrected command


def test_corrected_command_after_a_bad_seed_runs(tmp_path):
    out = tmp_path / "g"
    one_line(invoke("generate", "--tasks", "rotate", "--n", 1, "--seed", -1, "--out", out), 2, "--seed")
    result = invoke("generate", "--tasks", "rotate", "--n", 1, "--seed", 5, "--workers", 1, "--out", out)
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize("args, words", [
    (["--format", "aux-b", "--seed", -1], ["--seed must be >= 0"]),
    (["--format", "d-inbc", "--workers", 0], ["--workers must be at least 1"]),
    (["--format", "d-inbc", "--workers", -3], ["--workers must be at least 1"]),
    (["--format", "nope"], ["unknown format"]),
    (["--format", "d-inbc", "--export", "nope"], ["unknown export"]),
], ids=["aux-seed-1", "workers0", "workers-3", "format", "export"])
def test_bad_convert_options_write_nothing(args, words, ds, tmp_path):
    out = tmp_path / "c"
    one_line(invoke("convert", ds, *args, "--out", out), 2, *words)
    assert not out.exists()


def test_unwritable_cache_is_refused_before_the_run(tmp_path):
    out = tmp_path / "g"
    line = one_line(invoke("generate", "--tasks", "rotate", "--n", 1, "--workers", 1, "--out", out,
                           env={"VIMAGEN_CACHE": "/proc/vimagen-cache"}), 2, "VIMAGEN_CACHE")
    assert "resume" not in line and not out.exists()


def test_worker_storage_errors_reach_the_parent_as_oserror(tmp_path):
    from vimagen.generation.workers import WorkerFailed

    failed = WorkerFailed(0, "x", errno.ENOSPC, "No space left on device", str(tmp_path / "s.parquet"))
    err = OSError(failed.errno, failed.strerror, failed.filename)  # what LocalBackend raises for it
    from vimagen.cli import os_error_line

    assert "no space left" in os_error_line(err, resumable=True) and "s.parquet" in os_error_line(err)


# ------------------------------------------------------------------------------ 7. damaged inputs, conversions
def test_stats_on_a_truncated_shard_names_it(ds, tmp_path):
    bad = damaged_copy(ds, tmp_path / "t", "truncated")
    one_line(invoke("stats", bad), 2, "rotate-train-00000.parquet", "vimagen validate")


def test_show_on_a_bit_flipped_shard_is_one_line(ds, tmp_path):
    bad = damaged_copy(ds, tmp_path / "b", "flipped")
    out = tmp_path / "sheet.png"
    one_line(invoke("show", bad, "--out", out), 1, "damaged", "vimagen validate")
    assert not out.exists()
    no_temporaries(tmp_path)


def test_export_vima_on_a_bit_flipped_shard_is_one_line(ds, tmp_path):
    bad = damaged_copy(ds, tmp_path / "b", "flipped")
    # "is damaged" from the export itself; a source check that compares recorded hashes may refuse it first
    one_line(invoke("export", bad, "--format", "vima", "--out", tmp_path / "v"), 2, "rotate-train-00000.parquet")
    assert not (tmp_path / "v").exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]


def test_show_out_a_directory_is_refused_and_leaves_nothing(ds, tmp_path):
    target = tmp_path / "sheets"
    target.mkdir()
    one_line(invoke("show", ds, "--out", target), 2, "is a directory", "episode.png")
    assert listing(tmp_path) == {} and not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("command", ["stats", "show"])
def test_stats_and_show_on_a_conversion_say_so(command, conv, tmp_path):
    one_line(invoke(command, conv, *(["--out", tmp_path / "x.png"] if command == "show" else [])), 2,
             "conversion")


# -------------------------------------------------------------------------- 9. not a dataset, a shard file
@pytest.mark.parametrize("command", ["stats", "validate"])
@pytest.mark.parametrize("what", ["empty", "foreign", "shard", "missing"])
def test_stats_and_validate_name_what_they_were_given(command, what, ds, tmp_path):
    path = {"empty": tmp_path / "empty", "foreign": tmp_path / "foreign",
            "shard": sorted(ds.glob("*.parquet"))[0], "missing": tmp_path / "missing"}[what]
    if what == "empty":
        path.mkdir()
    if what == "foreign":
        path.mkdir()
        (path / "notes.txt").write_text("x")
    result = invoke(command, path)
    if command == "validate" and what in ("empty", "foreign"):
        assert result.exit_code != 0 and "Traceback" not in result.output  # validate's own report
        return
    word = {"empty": "not a dataset", "foreign": "not a dataset", "shard": "one shard", "missing": "does not exist"}
    line = one_line(result, 2, word[what])
    if what == "shard":
        assert f"vimagen {command} {ds}" in line


# ------------------------------------------------------------------------------------ 10. unreachable Ray
def test_unreachable_ray_address_fails_fast_in_one_line(tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "r"
    t0 = time.perf_counter()
    one_line(invoke("generate", "--tasks", "rotate", "--n", 1, "--backend", "ray", "--ray-address",
                    f"127.0.0.1:{port}", "--out", out), 2, "--ray-address", "cannot reach")
    assert time.perf_counter() - t0 < 30 and not out.exists()


def test_malformed_ray_address_is_refused(tmp_path):
    pytest.importorskip("ray")
    one_line(invoke("generate", "--tasks", "rotate", "--n", 1, "--backend", "ray", "--ray-address", "nohost",
                    "--out", tmp_path / "r"), 2, "host:port")


# ------------------------------------------------------------------------------ 11. workers above the cores
@pytest.mark.parametrize("command", ["generate", "convert"])
def test_workers_above_the_cores_are_capped_with_a_note(command, ds, tmp_path):
    from vimagen.generation.backends import default_workers

    many = default_workers() + 62
    out = tmp_path / "w"
    args = (["generate", "--tasks", "rotate", "--n", 1] if command == "generate" else
            ["convert", ds, "--format", "inbc"])
    result = invoke(*args, "--workers", many, "--out", out)
    assert result.exit_code == 0, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("note:") and f"running {default_workers()}" in lines[0]


# ---------------------------------------------------------------------- 12./13. progress and tables in a log
def test_progress_in_a_log_is_plain_lines(tmp_path, monkeypatch):
    import vimagen.generation.progress as progress

    monkeypatch.setattr(progress, "PLAIN_SECONDS", 0.0)
    result = invoke("generate", "--tasks", TASKS, "--n", 2, "--workers", 1, "--out", tmp_path / "p")
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    ticks = [ln for ln in lines if "ep/s, ETA" in ln]
    assert len(ticks) >= 2 and "failed seeds" in ticks[0] and "episodes (" in ticks[0]
    assert any(ln.startswith("  rotate: 1/1 episodes") for ln in lines)
    assert not any(c in result.stdout for c in "━\r\x1b")  # no bars, no cursor movement


def test_tables_in_a_log_are_full_width(ds):
    result = invoke("stats", ds)
    assert result.exit_code == 0
    header = next(ln for ln in result.stdout.splitlines() if "task" in ln and "size/ep" in ln)
    assert len(header.rstrip()) > 80  # every column on one line, as a terminal of any width would not give
    total = next(ln for ln in result.stdout.splitlines() if ln.strip().startswith("all"))
    assert "100.0%" in total


def test_plain_per_task_rates_count_from_each_tasks_first_episode(monkeypatch):
    from rich.console import Console

    import vimagen.generation.progress as progress
    from vimagen.generation.job import EpisodeDone, Job
    from vimagen.generation.manifest import Manifest
    from vimagen.recorder import GenerationConfig

    job = Job(GenerationConfig(("rotate", "twist"), "train", 20, 0), unit_size=10)
    console = Console(file=io.StringIO(), width=300)
    clock = [0.0]
    monkeypatch.setattr(progress.time, "perf_counter", lambda: clock[0])
    display = progress.PlainProgress(console, job, every=1e9)
    display.start(Manifest(job.fingerprint(), job.command(), len(job.units())))
    for task, start in (("rotate", 0.0), ("twist", 100.0)):  # twist starts once rotate is done
        for k in range(10):
            clock[0] = start + 1.0 + k
            display.event(EpisodeDone(task, True, 0, 0))
    display.stop()
    text = console.file.getvalue()
    assert "rotate: 10/10 episodes, 1.00 ep/s" in text and "twist: 10/10 episodes, 1.00 ep/s" in text


def test_terminal_bars_start_each_tasks_clock_at_its_first_episode():
    from rich.console import Console

    from vimagen.generation.job import EpisodeDone, Job
    from vimagen.generation.manifest import Manifest
    from vimagen.generation.progress import GenerationProgress
    from vimagen.recorder import GenerationConfig

    job = Job(GenerationConfig(("rotate", "twist"), "train", 4, 0))
    display = GenerationProgress(Console(file=io.StringIO(), force_terminal=True), job)
    display.start(Manifest(job.fingerprint(), job.command(), len(job.units())))
    try:
        display.event(EpisodeDone("rotate", True, 0, 0))
        tasks = {t.description: t for t in display.progress.tasks}
        assert tasks["rotate"].started and not tasks["twist"].started
    finally:
        display.stop()


# ------------------------------------------------------------------------------------ 14. dataset cards
def test_conversion_with_export_loads_as_its_samples(conv):
    import datasets

    card = (conv / "README.md").read_text()
    assert 'data_files: "*.parquet"' in card and "load_dataset" in card
    loaded = datasets.load_dataset(str(conv), split="train")
    meta = json.loads((conv / "meta.json").read_text())
    assert "conversations" in loaded.column_names and len(loaded) == meta["samples"]


def test_generate_card_snippet_runs_from_where_generate_ran(tmp_path, monkeypatch):
    import re

    import datasets

    monkeypatch.chdir(tmp_path)
    result = invoke("generate", "--tasks", "rotate", "--n", 1, "--workers", 1, "--out", "data/demo")
    assert result.exit_code == 0, result.output
    card = Path("data/demo/README.md").read_text()
    path = re.search(r'load_dataset\("([^"]+)"', card).group(1)
    assert path == "data/demo"
    assert len(datasets.load_dataset(path, split="train")) == 1


# ------------------------------------------------------------------------------- 15. VIMA export as a zip
def test_vima_export_is_a_zip_in_vimas_release_layout(ds, tmp_path):
    result = invoke("export", ds, "--format", "vima", "--out", tmp_path / "v")
    assert result.exit_code == 0, result.output
    zpath = tmp_path / "v" / "vima.zip"
    assert sorted(p.name for p in (tmp_path / "v").iterdir()) == ["vima.zip"]
    size_kb = zpath.stat().st_size / 1024
    assert "KB" in result.stdout or "MB" in result.stdout  # the summary says the size
    with zipfile.ZipFile(zpath) as z:
        names = z.namelist()
        # How LLaRA's notebook walks VIMA's zip: <root>/<task>/metadata.pkl, else <root>/<task>/<index>/<file>
        episodes, metas = {}, []
        for name in names:
            keys = name.split("/")
            assert keys[0] == "vima_v6" and not name.endswith("/")
            if len(keys) < 4:
                assert keys[-1] == "metadata.pkl"
                metas.append(name)
                continue
            episodes.setdefault("/".join(keys[:3]), []).append("/".join(keys[3:]))
        assert sorted(episodes) == ["vima_v6/rotate/000000", "vima_v6/visual_manipulation/000000"]
        assert {"obs.pkl", "action.pkl", "trajectory.pkl", "rgb_front/0.jpg"} <= set(episodes["vima_v6/rotate/000000"])
        json.dumps({m[: -len("/metadata.pkl")]: pickle.loads(z.read(m)) for m in metas})  # the notebook's JSON
        traj = pickle.loads(z.read("vima_v6/rotate/000000/trajectory.pkl"))
        assert traj["steps"] == 1 and "prompt_assets" in traj
        # the notebook keeps the trajectory, less its assets and object table, as JSON (action bounds as lists)
        kept = {k: v for k, v in traj.items() if k not in ("prompt_assets", "obj_id_to_info")}
        json.dumps({**kept, "action_bounds": {k: v.tolist() for k, v in kept["action_bounds"].items()}})
        assert all(set(a["segm"]) == {"front", "top", "obj_info"} for a in traj["prompt_assets"].values())
        assert z.getinfo("vima_v6/rotate/000000/obs.pkl").compress_type == zipfile.ZIP_DEFLATED
    folders = invoke("export", ds, "--format", "vima", "--layout", "folders", "--out", tmp_path / "f")
    assert folders.exit_code == 0
    folder_kb = sum(listing(tmp_path / "f").values()) / 1024
    assert size_kb < folder_kb / 5  # the pickles' segmentation stacks deflate well
    again = invoke("export", ds, "--format", "vima", "--out", tmp_path / "v2")
    assert again.exit_code == 0 and (tmp_path / "v2" / "vima.zip").read_bytes() == zpath.read_bytes()


def test_vima_layout_option_is_checked(ds, tmp_path):
    one_line(invoke("export", ds, "--format", "vima", "--layout", "tar", "--out", tmp_path / "v"), 2, "--layout")
    assert not (tmp_path / "v").exists()


# ------------------------------------------------------------------------------------------ 16. small things
def test_version_and_python_dash_m():
    from vimagen import __version__

    result = invoke("--version")
    assert result.exit_code == 0 and result.stdout.strip() == f"vimagen {__version__}"
    proc = subprocess.run([sys.executable, "-m", "vimagen", "--version"], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 0 and proc.stdout.strip() == f"vimagen {__version__}", proc.stderr


def test_help_shows_no_bool_placeholder():
    for command in ("generate", "convert", "export", "show"):
        result = invoke(command, "--help")
        assert result.exit_code == 0 and "<bool>" not in result.stdout, result.stdout


@pytest.mark.parametrize("name, magic", [("sheet.png", b"\x89PNG"), ("sheet.jpg", b"\xff\xd8\xff")])
def test_show_writes_what_the_name_says(name, magic, ds, tmp_path):
    result = invoke("show", ds, "--out", tmp_path / name)
    assert result.exit_code == 0, result.output
    assert (tmp_path / name).read_bytes()[:len(magic)] == magic
    assert "1 action)" in result.stdout  # not "1 actions"
    no_temporaries(tmp_path)


def test_show_by_task_and_seed_draws_that_episode(ds, tmp_path):
    from vimagen.dataset import iter_episodes

    rows = list(iter_episodes(ds, columns=["episode_id", "task", "seed"]))
    for index, row in enumerate(rows):
        by_index, by_seed = tmp_path / f"i{index}.png", tmp_path / f"s{index}.png"
        assert invoke("show", ds, "--episode", index, "--out", by_index).exit_code == 0
        result = invoke("show", ds, "--task", row["task"], "--seed", row["seed"], "--out", by_seed)
        assert result.exit_code == 0 and row["episode_id"] in result.stdout, result.output
        assert by_seed.read_bytes() == by_index.read_bytes()
    one_line(invoke("show", ds, "--task", "rotate", "--seed", 999, "--out", tmp_path / "x.png"), 2,
             "no episode of rotate seed 999", str(rows[0]["seed"]))
    one_line(invoke("show", ds, "--task", "twist", "--seed", 0, "--out", tmp_path / "x.png"), 2,
             "no episode of task 'twist'")
    one_line(invoke("show", ds, "--task", "rotate", "--out", tmp_path / "x.png"), 2, "--task and --seed go together")
    one_line(invoke("show", ds, "--episode", 0, "--task", "rotate", "--seed", 0, "--out", tmp_path / "x.png"), 2,
             "not both")
    one_line(invoke("show", ds, "--partition", "L1", "--out", tmp_path / "x.png"), 2, "--partition applies")
    one_line(invoke("show", ds, "--task", "rotate", "--seed", 0, "--partition", "L9", "--out", tmp_path / "x.png"),
             2, "unknown partition")
    assert not (tmp_path / "x.png").exists()


def test_show_draws_a_legend_and_the_rotation(ds):
    import json

    from vimagen.dataset import iter_episodes
    from vimagen.show import contact_sheet, legend, rotation_degrees

    row = next(r for r in iter_episodes(ds) if r["task"] == "rotate")
    angle = json.loads(row["task_info"])["angle_in_degree"]
    assert abs(rotation_degrees(row["actions"][0])) == angle  # the turn the prompt asks for, on the sheet
    sheet = contact_sheet(row)
    band = legend(sheet.shape[1], "suction")
    assert any((sheet[y: y + len(band)] == band).all() for y in range(sheet.shape[0] - len(band)))
    assert not (legend(sheet.shape[1], "spatula") == band).all()  # sweep start / end, no rotation


def test_show_refuses_an_unknown_image_suffix(ds, tmp_path):
    one_line(invoke("show", ds, "--out", tmp_path / "sheet.gif"), 2, ".png or .jpg")


def test_one_action_is_singular(tmp_path):
    result = invoke("generate", "--tasks", "rotate", "--n", 1, "--workers", 1, "--out", tmp_path / "one")
    assert result.exit_code == 0 and "holds 1 episode (1 action)" in result.stdout, result.stdout


def test_internvl_meta_paths_are_relative_to_the_file_with_relative(conv, tmp_path):
    out = tmp_path / "ivl"
    assert invoke("export", conv, "--format", "internvl", "--relative", "--out", out).exit_code == 0
    moved = tmp_path / "moved"
    out.rename(moved)
    entry = next(iter(json.loads((moved / "internvl_meta.json").read_text()).values()))
    assert not Path(entry["root"]).is_absolute() and not Path(entry["annotation"]).is_absolute()
    first = json.loads((moved / entry["annotation"]).read_text().splitlines()[0])
    image = first["image"] if isinstance(first["image"], str) else first["image"][0]
    assert (moved / entry["root"] / image).exists()


def test_validate_prints_no_raw_libpng_lines(ds, tmp_path):
    bad = damaged_copy(ds, tmp_path / "b", "flipped")
    result = invoke("validate", bad)
    assert result.exit_code == 1 and "does not decode" in result.stderr
    assert "libpng" not in result.stderr


def test_validate_on_a_running_generation_says_it_is_running(ds):
    fd = os.open(ds, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # what a running `vimagen generate` holds
        one_line(invoke("validate", ds), 1, "being written by a running vimagen")
    finally:
        os.close(fd)


def test_tasks_json_and_plain_output_in_a_pipe():
    from vimagen.sim.tasks import TASKS

    result = invoke("tasks", "--json")
    records = json.loads(result.stdout)
    assert result.exit_code == 0 and [r["task"] for r in records] == list(TASKS)
    assert {"task", "group", "end_effector", "max_steps", "partitions", "template"} == set(records[0])
    plain = invoke("tasks").stdout.splitlines()
    assert len(plain) == len(TASKS) + 1
    for line, r in zip(plain[1:], records):  # whole names and templates, one task a line
        assert line.startswith(r["task"] + "\t") and line.endswith(r["template"])


def _writing(proc, path: Path, workers: int, timeout: float = 900) -> set[int]:
    """Wait until a shard is finished and each of `workers` processes is writing one (its temporary shard is named
    by its pid): every worker then has its world and its SIGTERM handler, the state a stop must unwind. Returns
    those pids. The timeout only keeps a broken run from hanging the suite; the wait is for that state."""
    writers: set[int] = set()
    t0 = time.time()
    while len(writers) < workers or not list(path.glob("*.parquet")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < timeout, (writers, listing(path) if path.exists() else None)
        writers |= {int(p.name.rsplit("-", 1)[1]) for p in path.glob(".*.parquet.tmp-*")}
        time.sleep(0.02)
    return writers


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0] == "Z"  # a zombie has stopped too
    except (FileNotFoundError, ProcessLookupError):
        return True


@pytest.mark.parametrize("workers", [1, 2])
def test_sigterm_stops_workers_and_says_resume(workers, tmp_path):
    out = tmp_path / "t"
    cmd = [sys.executable, "-m", "vimagen", "generate", "--tasks", TASKS, "--n", 400, "--unit-size", 1,
           "--workers", workers, "--out", out]
    proc = subprocess.Popen([str(c) for c in cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "default"})
    try:
        writers = _writing(proc, out, workers)
        assert (proc.pid in writers) == (workers == 1)  # one worker runs in the process itself
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert all(_gone(pid) for pid in writers), writers
    assert proc.returncode == 128 + signal.SIGTERM, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "stopped" in lines[0] and "run the same command again to resume" in lines[0], err
    assert "leaked" not in err and "Traceback" not in err
    no_temporaries(out)


def test_a_simulator_client_cut_short_by_a_signal_is_finalised_silently():
    """A SIGTERM inside pybullet's connect leaves a BulletClient without `_client`; its finaliser must not print
    "Exception ignored in BulletClient.__del__" beside the one line a stopped run says."""
    import gc

    from vimagen.sim.world import _Client

    hits, hook = [], sys.unraisablehook
    sys.unraisablehook = hits.append
    try:
        half = _Client.__new__(_Client)
        half._shapes = {}  # what __init__ had set when the signal came
        del half
        gc.collect()
    finally:
        sys.unraisablehook = hook
    assert hits == []
