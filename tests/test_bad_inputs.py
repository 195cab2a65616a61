"""Issue 15, "Also": bad values, tracebacks and silences of the command lines, each driven from the CLI: exit code,
exactly one stderr line without a traceback, and nothing written (or the directory left as it was)."""
from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from typer.testing import CliRunner

from vimagen.cli import app

runner = CliRunner()


def invoke(*args, env=None):
    return runner.invoke(app, [str(a) for a in args], env=env)


def one_line(result, code: int, *words: str) -> str:
    assert result.exit_code == code, (result.exit_code, result.output)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in result.output, result.stderr
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


EVAL = ["eval", "--policy", "oracle", "--partitions", "L1", "--tasks", "rotate", "--episodes", 1, "--workers", 1]


@pytest.mark.parametrize("args, words", [
    (["--tasks", ""], "--tasks is empty"),
    (["--partitions", "L1,,L1"], "empty item"),
    (["--partitions", "L1,L1"], "names L1 twice"),
    (["--noise", ","], "empty part"),
    (["--policy", "oracle:zzz"], "takes no argument"),
    (["--policy", "detector-oracle:x"], "takes no argument"),
    (["--workers", 0], "at least 1"),
    (["--workers", -2], "at least 1"),
    (["--timeout", "inf"], "finite"),
    (["--timeout", 0], "finite"),
    (["--retries", 1000000], "between 0 and 10"),
    (["--image-order", "sideways"], "unknown --image-order"),
    (["--max-history", -1], "--max-history must be >= 0"),
    (["--episodes", 1000000000000], "at most 100000"),
    (["--max-tokens", 0], "--max-tokens must be at least 1"),
])
def test_bad_eval_values_are_refused_before_anything_is_written(args, words, tmp_path):
    out = tmp_path / "e"
    one_line(invoke(*EVAL, *args, "--out", out), 2, words)
    assert not out.exists()


SWEEP = ["sweep", "--policy", "detector-oracle", "--partitions", "L1", "--tasks", "rotate", "--episodes", 1]


@pytest.mark.parametrize("args, words", [
    (["--levels", "0,,1"], "empty item"),
    (["--workers", 0], "at least 1"),
    (["--workers", -2], "at least 1"),
    (["--partitions", ""], "empty"),
])
def test_bad_sweep_values_are_refused(args, words, tmp_path):
    out = tmp_path / "s"
    one_line(invoke(*SWEEP, *args, "--out", out), 2, words)
    assert not out.exists()


def test_a_mistyped_sweep_policy_leaves_nothing_and_the_fix_runs(tmp_path):
    out = tmp_path / "s"
    one_line(invoke(*SWEEP[:2], "detector-orcale", *SWEEP[3:], "--levels", "0", "--workers", 1, "--out", out), 2,
             "unknown policy")
    assert not (out / "sweep.json").exists()
    fixed = invoke(*SWEEP, "--levels", "0", "--workers", 1, "--out", out)
    assert fixed.exit_code == 0, fixed.output


def test_convert_export_list_with_only_a_comma_is_refused(small_dataset, tmp_path):
    one_line(invoke("convert", small_dataset, "--format", "d-inbc", "--export", ",", "--out", tmp_path / "c"), 2,
             "--export is empty")
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_policy_module_with_a_syntax_error_is_one_line(workers, tmp_path, monkeypatch):
    (tmp_path / "badsyntax.py").write_text("def f(request):\n    return 'x' +\n")
    monkeypatch.chdir(tmp_path)
    line = one_line(invoke(*EVAL[:2], "badsyntax:f", *EVAL[3:-1], workers, "--out", "e"), 2, "SyntaxError",
                    "badsyntax.py, line 2")
    assert "fix the module" in line and not (tmp_path / "e").exists()


def test_a_hanging_in_process_policy_is_stopped_by_timeout(tmp_path, monkeypatch):
    (tmp_path / "hangs.py").write_text("import time\ndef f(request):\n    time.sleep(3600)\n")
    monkeypatch.chdir(tmp_path)
    result = invoke(*EVAL[:2], "hangs:f", *EVAL[3:], "--timeout", 0.5, "--out", "e")
    one_line(result, 1, "every one of the 1 episodes ended on a policy error", "did not answer within --timeout 0.5")


def test_eval_out_where_nothing_can_be_made_is_one_line():
    one_line(invoke(*EVAL, "--out", "/proc/x"), 1, "/proc/x")


class _NotJSON(BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass

    def do_GET(self):
        body = b"<html>this is a web page</html>"
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


class _Models(_NotJSON):
    def do_GET(self):
        body = json.dumps({"object": "list", "data": [{"id": "tiny", "object": "model", "created": 0,
                                                       "owned_by": "t"}]}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)


def _serve(handler):
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    httpd.daemon_threads = True
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    return httpd, f"openai:http://127.0.0.1:{httpd.server_address[1]}/v1"


def test_a_models_reply_that_is_not_json_is_one_line(tmp_path):
    httpd, url = _serve(_NotJSON)
    try:
        one_line(invoke(*EVAL[:2], url, *EVAL[3:], "--out", tmp_path / "e"), 2, "not a models list", "/v1")
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert not (tmp_path / "e").exists()


@pytest.mark.parametrize("workers", [1, 2])
def test_a_model_the_server_does_not_serve_is_refused_with_any_worker_count(workers, tmp_path):
    httpd, url = _serve(_Models)
    try:
        one_line(invoke(*EVAL[:2], url, *EVAL[3:-1], workers, "--model", "nosuch", "--out", tmp_path / "e"), 2,
                 "does not serve model 'nosuch'")
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert not (tmp_path / "e").exists()


def test_merge_help_says_what_it_accepts():
    assert "absent, or an empty directory" in " ".join(invoke("merge", "--help").output.split())


def test_serving_options_reach_the_server(tmp_path):
    """--max-tokens, --system-prompt and the API key (--api-key or $OPENAI_API_KEY) are what the server gets."""
    seen = []

    class Chat(_Models):
        def do_POST(self):
            body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
            seen.append((body, self.headers.get("Authorization")))
            data = json.dumps({"id": "c", "object": "chat.completion", "created": 0, "model": "tiny",
                               "choices": [{"index": 0, "finish_reason": "stop",
                                            "message": {"role": "assistant", "content": "no idea"}}]}).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

    httpd, url = _serve(Chat)
    try:
        result = invoke(*EVAL[:2], url, *EVAL[3:], "--max-tokens", 64, "--system-prompt", "You are a robot.",
                        "--out", tmp_path / "a", env={"OPENAI_API_KEY": "sk-from-env"})
        assert result.exit_code == 0, result.output
        body, auth = seen[-1]
        assert body["max_tokens"] == 64 and auth == "Bearer sk-from-env"
        assert body["messages"][0] == {"role": "system", "content": "You are a robot."}
        assert body["messages"][1]["role"] == "user"
        result = invoke(*EVAL[:2], url, *EVAL[3:], "--api-key", "sk-given", "--out", tmp_path / "b")
        assert result.exit_code == 0, result.output
        body, auth = seen[-1]
        assert auth == "Bearer sk-given" and body["messages"][0]["role"] == "user" and body["max_tokens"] == 256
    finally:
        httpd.shutdown()
        httpd.server_close()
    config = json.loads((tmp_path / "a" / "eval.json").read_text())["config"]
    assert config["max_tokens"] == 64 and config["system_prompt"] == "You are a robot."
    assert "sk-" not in (tmp_path / "a" / "eval.json").read_text()  # the key is never written
    assert "max_tokens" not in json.loads((tmp_path / "b" / "eval.json").read_text())["config"]


# ------------------------------------------------------------------------------------------------ signals, dead workers
def _cli(args, cwd, **kwargs):
    import os
    import subprocess
    import sys

    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent.parent), str(cwd)])}
    return subprocess.Popen([sys.executable, "-c", "from vimagen.cli import app; app()", *map(str, args)], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **kwargs)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_worker_that_calls_os_exit_is_one_line_and_leaves_no_temporaries(workers, tmp_path):
    (tmp_path / "dies.py").write_text("import os\ndef f(request):\n    os._exit(7)\n")
    proc = _cli([*EVAL[:2], "dies:f", "--partitions", "L1", "--tasks", "rotate,visual_manipulation", "--episodes", 2,
                 "--workers", workers, "--out", "e"], tmp_path)
    _, stderr = proc.communicate(timeout=300)
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert proc.returncode == 1 and len(lines) == 1 and "a worker process died" in lines[0], stderr
    assert not [p.name for p in (tmp_path / "e").iterdir() if ".tmp" in p.name]


def test_a_broken_pool_is_stopped_with_its_manager_thread_ended(tmp_path):
    """The exit hook of concurrent.futures writes unlocked to the wake-up pipe that a broken pool's manager thread
    closes; a write that meets the closing prints a traceback after the one-line error (the likely cause of the
    test above failing about once in 50 runs). _stop returns only once that thread has ended."""
    import multiprocessing
    import os
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    from vimagen.evaluation.run import _stop
    from vimagen.recorder import temp_name

    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    futures = [pool.submit(os._exit, 7) for _ in range(3)]
    with pytest.raises(BrokenProcessPool):
        futures[0].result(timeout=120)
    manager = pool._executor_manager_thread
    temp_name(tmp_path / "rotate-L1-00000.parquet").write_bytes(b"")  # what a killed shard writer leaves
    _stop(pool, tmp_path)
    assert manager is None or not manager.is_alive()
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("sig, code, words", [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "stopped by SIGTERM")])
def test_a_signal_during_eval_is_one_line_and_leaves_finished_shards_only(sig, code, words, tmp_path, default_sigint):
    import os
    import signal
    import time

    (tmp_path / "slow.py").write_text("import time\ndef f(request):\n    time.sleep(0.5)\n    return 'no idea'\n")
    proc = _cli([*EVAL[:2], "slow:f", "--partitions", "L1", "--tasks", "rotate,visual_manipulation", "--episodes", 10,
                 "--workers", 2, "--out", "e"], tmp_path, preexec_fn=default_sigint)
    deadline = time.time() + 240
    while time.time() < deadline and not list((tmp_path / "e").glob(".*.tmp-*")):  # workers are writing shards
        time.sleep(0.2)
    time.sleep(1.0)
    if sig == "SIGINT":
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C reaches the whole process group
    else:
        proc.send_signal(signal.SIGTERM)  # scancel / kill: the parent only
    _, stderr = proc.communicate(timeout=120)
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert proc.returncode == code and len(lines) == 1 and words in lines[0], stderr
    assert "Traceback" not in stderr
    assert not [p.name for p in (tmp_path / "e").iterdir() if ".tmp" in p.name]


# ------------------------------------------------------------------------------------------------ odd files
@pytest.fixture
def fifo_dataset(tmp_path):
    import os

    out = tmp_path / "ds"
    assert invoke("generate", "--tasks", "rotate", "--n", 1, "--workers", 1, "--out", out).exit_code == 0
    os.mkfifo(out / "zz-train-00000.parquet")
    return out


@pytest.mark.parametrize("command", ["stats", "convert"])
def test_a_fifo_named_like_a_shard_is_one_line_not_a_hang(command, fifo_dataset, tmp_path):
    before = sorted(p.name for p in fifo_dataset.iterdir())
    args = [command, fifo_dataset] + (["--format", "d-inbc", "--workers", 1, "--allow-partial", "--out",
                                       tmp_path / "c"] if command == "convert" else [])
    one_line(invoke(*args), 2, "not a regular file")
    assert sorted(p.name for p in fifo_dataset.iterdir()) == before


def test_validate_names_a_fifo(fifo_dataset):
    result = invoke("validate", fifo_dataset)
    assert result.exit_code == 1 and "zz-train-00000.parquet: not a regular file" in result.stderr


def test_validate_and_stats_on_an_eval_run_name_it(tmp_path):
    out = tmp_path / "ev"
    assert invoke(*EVAL, "--out", out).exit_code == 0
    for command in ("validate", "stats"):
        one_line(invoke(command, out), 2, "is an evaluation output", "summary.md")


def test_a_second_convert_on_a_busy_output_is_one_line(small_dataset, tmp_path):
    import fcntl
    import os

    out = tmp_path / "c"
    out.mkdir()
    fd = os.open(out, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running convert holds it
        one_line(invoke("convert", small_dataset, "--format", "d-inbc", "--workers", 1, "--out", out), 2,
                 "another vimagen run is writing")
    finally:
        os.close(fd)
    assert list(out.iterdir()) == []
