"""`vimagen eval` and `vimagen sweep` on Ray: against a Ray head this test starts on 127.0.0.1 (and stops), the sweep
gives the sweep.csv of the local backend, resumes, and an address where no cluster answers is one line before
anything is written."""
import csv
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vimagen.cli import app

ray = pytest.importorskip("ray")
runner = CliRunner()
SWEEP = ["sweep", "--policy", "oracle", "--noise-kind", "loc", "--levels", "0,0.5", "--partitions", "L1",
         "--tasks", "rotate,visual_manipulation", "--episodes", "2", "--workers", "1"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def head():
    """A Ray head of 2 CPUs on 127.0.0.1 in its own session (its processes are one group: stopped together, and no
    other Ray on this machine is touched); its workers import this checkout, as the test does.

    It inherits the run's Ray token (tests/conftest.py): Ray 2.61 requires one on every cluster, and this process
    joins the head through `vimagen` with the same."""
    ray_bin = Path(sys.executable).with_name("ray")
    if not ray_bin.exists():
        pytest.skip("the ray command is not installed beside this Python")
    temp = tempfile.mkdtemp(prefix="vgr")  # short: Ray's socket paths must fit in 107 characters
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "RAY_USAGE_STATS_ENABLED": "0"}
    args = [str(ray_bin), "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
            "--num-cpus=2", "--include-dashboard=false", f"--temp-dir={temp}", "--disable-usage-stats",
            f"--dashboard-port={_free_port()}", f"--dashboard-agent-listen-port={_free_port()}",
            f"--ray-client-server-port={_free_port()}", f"--metrics-export-port={_free_port()}"]
    address = f"127.0.0.1:{port}"
    for attempt in range(2):  # on a loaded machine Ray's own 30 s start-up limit can pass: try once more
        log = Path(temp) / f"head-{attempt}.log"
        with open(log, "w") as f:
            proc = subprocess.Popen(args, env=env, stdout=f, stderr=subprocess.STDOUT, start_new_session=True)
        if _wait_until_started(proc, log):
            break
        _stop_group(proc)
    else:
        heads = (p.read_text(errors="replace").splitlines() for p in sorted(Path(temp).glob("head-*.log")))
        logs = " | ".join(lines[-1].strip() for lines in heads if lines)  # each start's last word
        shutil.rmtree(temp, ignore_errors=True)
        pytest.fail(f"ray start --head did not come up twice: {logs}")
    try:
        yield address
    finally:
        _stop_group(proc)
        shutil.rmtree(temp, ignore_errors=True)


def _wait_until_started(proc, log: Path, timeout: float = 180) -> bool:
    """`ray start` says so once the node has registered (an open port alone comes before that)."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        if "Ray runtime started" in log.read_text(errors="replace"):
            return True
        time.sleep(0.5)
    return False


def _stop_group(proc) -> None:
    """The head's processes, and only them: SIGTERM to its process group, SIGKILL to what is left."""
    for sig, grace in ((signal.SIGTERM, 5), (signal.SIGKILL, 0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        time.sleep(grace)
    proc.wait(10)


def _success_columns(path: Path) -> list[tuple]:
    with open(path / "sweep.csv") as f:
        return [(r["partition"], r["task"], r["level"], r["episodes"], r["successes"], r["success"])
                for r in csv.DictReader(f)]


def _episodes(cell: Path) -> list[tuple]:
    import pyarrow.parquet as pq

    rows = []
    for shard in sorted(cell.glob("*.parquet")):
        table = pq.read_table(shard, columns=["task", "partition", "seed", "success", "steps", "failure"])
        rows += [tuple(r.values()) for r in table.to_pylist()]
    return rows


def test_sweep_on_a_ray_head_equals_the_local_sweep(head, tmp_path):
    local = runner.invoke(app, [*SWEEP, "--out", str(tmp_path / "local")])
    assert local.exit_code == 0, local.output
    on_ray = runner.invoke(app, [*SWEEP, "--backend", "ray", "--ray-address", head, "--out", str(tmp_path / "ray")])
    assert on_ray.exit_code == 0, on_ray.output
    assert _success_columns(tmp_path / "ray") == _success_columns(tmp_path / "local")
    assert (tmp_path / "ray" / "sweep.csv").read_text() == (tmp_path / "local" / "sweep.csv").read_text()
    for cell in ("loc=0", "loc=0.5"):  # one Ray task per unit: every shard back in the output, the same episodes
        names = sorted(p.name for p in (tmp_path / "ray" / cell).glob("*.parquet"))
        assert names == sorted(p.name for p in (tmp_path / "local" / cell).glob("*.parquet")) and len(names) == 2
        assert _episodes(tmp_path / "ray" / cell) == _episodes(tmp_path / "local" / cell)
    assert not list((tmp_path / "ray").rglob(".*.tmp-*"))


def test_eval_on_a_ray_head_equals_the_local_eval_and_resumes(head, tmp_path):
    args = ["eval", "--policy", "oracle", "--partitions", "L1", "--tasks", "rotate,visual_manipulation",
            "--episodes", "2", "--workers", "1"]
    local = runner.invoke(app, [*args, "--out", str(tmp_path / "local")])
    assert local.exit_code == 0, local.output
    ray_args = [*args, "--backend", "ray", "--ray-address", head, "--out", str(tmp_path / "ray")]
    on_ray = runner.invoke(app, ray_args)
    assert on_ray.exit_code == 0, on_ray.output
    assert _episodes(tmp_path / "ray") == _episodes(tmp_path / "local") and len(_episodes(tmp_path / "ray")) == 4

    # resume: a lost shard is evaluated again on Ray; the other is kept as it is
    shards = sorted((tmp_path / "ray").glob("*.parquet"))
    kept = (shards[1], shards[1].stat().st_mtime_ns)
    shards[0].unlink()
    again = runner.invoke(app, ray_args)
    assert again.exit_code == 0, again.output
    assert shards[0].exists() and shards[1].stat().st_mtime_ns == kept[1]
    assert _episodes(tmp_path / "ray") == _episodes(tmp_path / "local")
    summary = (tmp_path / "ray" / "summary.md").read_text()
    assert summary == (tmp_path / "local" / "summary.md").read_text()


@pytest.mark.parametrize("command", ["eval", "sweep"])
def test_unreachable_ray_address_is_one_line_and_writes_nothing(command, tmp_path):
    port = _free_port()  # nothing listens there
    args = SWEEP if command == "sweep" else ["eval", "--policy", "oracle", "--partitions", "L1", "--episodes", "1"]
    out = tmp_path / "out"
    result = runner.invoke(app, [*args, "--backend", "ray", "--ray-address", f"127.0.0.1:{port}", "--out", str(out)])
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--ray-address" in lines[0] and "cannot reach" in lines[0], result.output
    assert not out.exists()
    other = runner.invoke(app, [*args, "--ray-address", f"127.0.0.1:{port}", "--out", str(out)])
    assert other.exit_code == 2 and "--ray-address needs --backend ray" in other.output and not out.exists()
