"""kill -9 during `vimagen convert --export` at random moments, three times over (the whole job, the main process
alone, the whole job), then the same command once more:
the conversion and its exports are byte for byte those of an uninterrupted run, and no temporary is left."""
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time

from typer.testing import CliRunner

from converters.validate import validate_converted
from vimagen.cli import app

KILLS = 3  # even kills take the whole process group, odd ones the main process only: both kinds are met


def _locked(path) -> bool:
    """Whether some process holds a flock on directory `path` (read from /proc/locks: taking the lock ourselves
    to test it could make the convert we watch refuse to start)."""
    try:
        inode = os.stat(path).st_ino
        with open("/proc/locks") as f:
            return any("FLOCK" in line and line.split()[-3].endswith(f":{inode}") for line in f)
    except (FileNotFoundError, IndexError):
        return False


def _start(cli, out, timeout: float = 60) -> tuple[subprocess.Popen, float]:
    """Start the command; return it once it holds the output's lock (its conversion began) or has ended."""
    proc = subprocess.Popen(cli, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + timeout
    while proc.poll() is None and not _locked(out):
        assert time.monotonic() < deadline, "the conversion did not start"
        time.sleep(0.002)
    return proc, time.monotonic()


def _gone(pgid: int, timeout: float = 20) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.02)
    return False


def _contents(path) -> dict[str, str]:
    """Every file under `path` by relative name: its SHA-256, or for meta.json its JSON less what may differ
    between runs (time taken, the command with its --out; the card only has to be there)."""
    out = {}
    for p in sorted(path.rglob("*")):
        if p.is_file():
            name = str(p.relative_to(path))
            if name == "README.md":  # the conversion's card may name its directory
                out[name] = "present"
            elif name.endswith("internvl_meta.json"):  # its paths are absolute: they name the directory
                out[name] = p.read_text().replace(str(path.resolve()), "OUT")
            elif name == "meta.json":
                meta = json.loads(p.read_text())
                out[name] = json.dumps({k: v for k, v in meta.items() if k not in ("seconds", "command")},
                                       sort_keys=True)
            else:
                out[name] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def test_killed_convert_resumes_byte_identical(small_dataset, tmp_path):
    def cli(out):
        return [sys.executable, "-m", "vimagen.cli", "convert", str(small_dataset), "--format", "aux-d",
                "--workers", "2", "--export", "llara,internvl", "--out", str(out)]

    clean = tmp_path / "clean"
    started = time.monotonic()
    result = CliRunner().invoke(app, cli(clean)[3:])
    assert result.exit_code == 0, result.output
    work = time.monotonic() - started  # the conversion and its exports, past the imports

    # Three kills at random moments of the work; a run that finishes before its kill leaves a complete output
    # (compared below too) and the kills go on in a new directory.
    rng = random.Random(11)
    outputs, out, kills = [], None, 0
    for attempt in range(15):
        if kills == KILLS:
            break
        if out is None:
            out = tmp_path / f"killed{len(outputs)}"
            outputs.append(out)
        proc, _ = _start(cli(out), out)
        time.sleep(rng.uniform(0, 0.7 * work))
        try:
            if kills % 2:
                os.kill(proc.pid, signal.SIGKILL)  # the main process only: its pool workers die with it
            else:
                os.killpg(proc.pid, signal.SIGKILL)  # the whole job, as `kill -9 -PGID` or an OOM kill
        except ProcessLookupError:
            pass
        if proc.wait(timeout=60) != -signal.SIGKILL:
            out = None
            continue
        kills += 1
        assert _gone(proc.pid), "a worker outlived the killed convert"
        leftovers = sorted(p.name for p in out.iterdir() if ".tmp-" in p.name)
        if leftovers and (out / "meta.json").exists():
            problems = validate_converted(out)
            for name in leftovers:
                assert any(p.startswith(f"{name}: temporary") for p in problems), (name, problems)
    assert kills == KILLS, f"only {kills} of {attempt} runs were killed before they finished"

    for out in outputs:
        result = CliRunner().invoke(app, cli(out)[3:])  # the same command again
        assert result.exit_code == 0, result.output
        assert _contents(out) == _contents(clean), f"{out.name} differs from the uninterrupted conversion"
        assert validate_converted(out) == []
    assert not [p for p in tmp_path.rglob("*") if ".tmp-" in p.name], "temporaries left behind"
