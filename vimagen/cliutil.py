"""What every command line of this project shares: the consoles, one-line errors and exit codes, and the checks
of options and output paths made before anything is written.

`vimagen` (vimagen/cli.py), its `convert`/`export` (converters/cli.py) and `eval`/`sweep` (vimagen/evaluation/cli.py)
commands and `litevlp-train` import these from here, so no CLI module imports another.
"""
from __future__ import annotations

import errno
import functools
import os
import signal
import threading
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape

from vimagen.writers import meant

console = Console(highlight=False)
err_console = Console(stderr=True, highlight=False)
SEED_MAX = 2 ** 63 - 1  # seeds are stored as int64
LOG_WIDTH = 400  # columns of tables and lines when stdout is a log file or a pipe, not a terminal


class UsageError(Exception):
    """A mistake in the command's input: reported as one line, exit code 2."""


class Stopped(KeyboardInterrupt):
    """SIGTERM (scancel, kill, a container stopping): handled like Ctrl-C, so workers stop and temporaries go."""


def fail(message: str, code: int = 2) -> None:
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def note(message: str) -> None:
    err_console.print(f"note: {message}", highlight=False, soft_wrap=True, markup=False)


def plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _fit_consoles() -> None:
    """A log file or a pipe gets whole lines and full-width tables (rich would wrap them at 80 columns)."""
    for c in (console, err_console):
        c.width = None if c.file.isatty() else LOG_WIDTH  # rich reads sys.stdout/stderr as they are now
        c.soft_wrap = not c.file.isatty()


def os_error_line(err: OSError, fix: str = "choose another --out", resumable: bool = False) -> str:
    """One line naming what could not be written (or read), why, and what to do."""
    from vimagen.cache import cache_root

    path = meant(str(err.filename)) if err.filename else ""
    if err.filename2:
        path = f"{path} -> {err.filename2}"
    if path and Path(str(err.filename)).resolve().is_relative_to(cache_root().resolve()):
        fix = "set VIMAGEN_CACHE to a writable directory"
    why = {
        errno.ENOSPC: "no space left on the device",
        errno.EDQUOT: "disk quota exceeded",
        errno.EROFS: "the file system is read-only",
        errno.EACCES: "permission denied",
        errno.EPERM: "operation not permitted",
        errno.ENOTDIR: "a part of the path is a file, not a directory",
        errno.EEXIST: "a file is in the way",
        errno.EISDIR: "it is a directory",
        errno.ENOENT: "no such file or directory (it cannot be created there)",
    }.get(err.errno, err.strerror or str(err))
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        fix = "free some space and run the same command again" + (" to resume" if resumable else "")
    return f"cannot write {path}: {why}; {fix}" if path else f"{why}; {fix}"


def one_line_errors(fix: str = "choose another --out", resumable: bool = False):
    """Wrap a command: OSError, damaged inputs and SIGTERM become one line and an exit code, not a traceback."""

    def wrap(command):
        @functools.wraps(command)
        def run(*args, **kwargs):
            _fit_consoles()
            main = threading.current_thread() is threading.main_thread()
            previous = signal.signal(signal.SIGTERM, _sigterm) if main else None
            try:
                return command(*args, **kwargs)
            except OSError as err:
                if os.environ.get("VIMAGEN_DEBUG"):
                    raise
                if not err.filename and kwargs.get("out") is not None:  # pyarrow's errors name no file
                    err = OSError(err.errno, err.strerror or str(err), str(kwargs["out"]))
                fail(os_error_line(err, fix, resumable), code=1)
            except Stopped:
                fail("stopped by SIGTERM; run the same command again to resume", code=128 + signal.SIGTERM)
            except KeyboardInterrupt:
                fail("interrupted; run the same command again to resume", code=130)
            finally:
                if main:
                    signal.signal(signal.SIGTERM, previous)

        return run

    return wrap


def _sigterm(signum, frame) -> None:
    raise Stopped()  # every worker process is spawned, so none inherits this handler


def check_seed(seed: int, span: int = 0, option: str = "--seed") -> None:
    """Refuse a seed before anything is written: negative, or past int64 once the job's `span` is added."""
    if seed < 0:
        raise UsageError(f"{option} must be >= 0 (got {seed})")
    if seed > SEED_MAX - span:
        raise UsageError(f"{option} must be at most {SEED_MAX - span} (got {seed}): seeds are stored as int64 "
                         f"and this job uses seeds up to {option} + {span}")


def check_workers(workers: int | None, option: str = "--workers") -> int | None:
    """Refuse 0 or fewer; above the cores this process may use, say so and use every core (more only slows)."""
    from vimagen.generation.backends import default_workers

    if workers is None:
        return None
    if workers < 1:
        raise UsageError(f"{option} must be at least 1 (got {workers})")
    cores = default_workers()
    if workers > cores:
        note(f"{option} {workers} is more than the {cores} cores this process may use; running {cores}")
        return cores
    return workers


def check_writable_cache() -> None:
    """The asset cache must be writable before a run starts (its workers would each fail later)."""
    import tempfile

    from vimagen.cache import cache_root

    root = cache_root()
    try:
        root.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=root).close()
    except OSError as err:
        raise UsageError(f"cannot write the asset cache {root}: {err.strerror}; set VIMAGEN_CACHE to a writable "
                         f"directory") from None


def check_out_path(out: Path, option: str = "--out", directory: bool = True) -> None:
    """An output path that cannot be made: a file where a directory must be (itself or a parent), a symlink loop."""
    real_path(out, option)
    if directory and out.exists() and not out.is_dir():
        raise UsageError(f"{option} {out} is a file; give a directory")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise UsageError(f"{option} {out}: {parent} is a file, not a directory; choose another {option}")
            break


def real_path(path: Path, option: str = "--out") -> Path:
    """`path` with every symlink followed (as far as it exists). Raises UsageError for a symlink loop."""
    try:
        return Path(path).resolve()
    except (RuntimeError, OSError) as err:  # Python 3.11/3.12 raise RuntimeError on a loop, 3.13 OSError
        raise UsageError(f"{option} {path}: cannot follow its symlinks ({err}); choose another {option}") from None


def check_apart(out: Path, inputs, option: str = "--out") -> None:
    """Refuse an output that is one of the command's inputs, lies inside one or holds one: a tool never writes
    into what it reads (symlinks followed). Raises UsageError naming the input."""
    where = real_path(out, option)
    for given in inputs:
        source = real_path(given, "input")
        source = source.parent if source.is_file() else source
        if where == source or where.is_relative_to(source):
            raise UsageError(f"{option} {out} is inside its own input {given}; choose a {option} outside it")
        if source.is_relative_to(where):
            raise UsageError(f"{option} {out} holds the input {given}; choose a {option} that does not contain it")


def comma_list(spec: str, option: str) -> tuple[str, ...]:
    """The items of a comma list option. Raises UsageError for an empty list, an empty item or a repeated one."""
    items = [s.strip() for s in (spec or "").split(",")]
    if not any(items):
        raise UsageError(f"{option} is empty; give a comma list")
    if not all(items):
        raise UsageError(f"{option} {spec!r} has an empty item; write the items separated by single commas")
    repeated = sorted({s for s in items if items.count(s) > 1})
    if repeated:
        raise UsageError(f"{option} names {repeated[0]} twice")
    return tuple(items)
