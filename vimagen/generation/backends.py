"""Where units run: in this process, in local worker processes, or as Ray tasks. All give the same shards.

Each backend's `run(units, out_dir, config)` is a generator yielding `EpisodeDone` after every seed tried and a
`UnitResult` once that unit's shard is complete in `out_dir`; closing it stops every worker it started.

Local workers are spawned processes (workers.py), each with its own PyBullet World.

Ray tasks write their shard into a local temporary directory and return its bytes, which the driver writes into
`out_dir`: the output lands on the driver's machine whatever the cluster's file systems. `ray_session`, `ray_map`
and `check_backend` are what the evaluation (`vimagen eval`, `vimagen sweep`) runs its units on as well.
"""
from __future__ import annotations

import logging
import os
import queue
import socket
import tempfile
from collections.abc import Callable
from contextlib import closing, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from vimagen.generation import workers
from vimagen.generation.generate import iter_unit
from vimagen.generation.job import GenerationError, UnitResult, WorkUnit
from vimagen.generation.workers import WorkerFailed
from vimagen.recorder import GenerationConfig
from vimagen.sim.world import World
from vimagen.writers import temp_glob, write_bytes_atomic

BACKENDS = ("local", "ray")


def default_workers() -> int:
    """Every core this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


# --------------------------------------------------------------------------------------------- local
class LocalBackend:
    """`workers` processes on this machine. One worker (or one unit) runs in this process itself unless
    `in_process` is False."""

    def __init__(self, workers: int | None = None, in_process: bool | None = None):
        self.workers = workers or default_workers()
        self.in_process = in_process

    def run(self, units: list[WorkUnit], out_dir: Path, config: GenerationConfig) -> Iterator:
        here = self.in_process if self.in_process is not None else (self.workers == 1 or len(units) == 1)
        yield from (self._run_here if here else self._run_pool)(units, out_dir, config)

    def _run_here(self, units, out_dir, config) -> Iterator:
        world = World()
        try:
            for unit in units:
                yield (yield from iter_unit(unit, out_dir, config, world))
        finally:
            world.close()

    def _run_pool(self, units, out_dir, config) -> Iterator:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        todo, events = ctx.Queue(), ctx.Queue()
        for unit in units:
            todo.put(unit)
        n = min(self.workers, len(units))
        for _ in range(n):
            todo.put(None)
        procs = [ctx.Process(target=workers.main, name=f"vimagen-worker-{i}", daemon=True,
                             args=(i, os.getpid(), todo, events, str(out_dir), config.to_dict()))
                 for i in range(n)]
        for proc in procs:
            proc.start()
        try:
            left = len(units)
            while left:
                try:
                    event = events.get(timeout=0.5)
                except queue.Empty:
                    for i, proc in enumerate(procs):
                        if proc.exitcode not in (None, 0):
                            raise GenerationError(f"worker {i} died (exit code {proc.exitcode}); run the same "
                                                  f"command again to resume") from None
                    continue
                if isinstance(event, WorkerFailed):
                    if event.errno is not None:
                        raise OSError(event.errno, event.strerror, event.filename)
                    raise GenerationError(f"worker {event.worker}: {event.message}")
                if isinstance(event, UnitResult):
                    left -= 1
                yield event
            for proc in procs:  # all done: the workers are leaving on their own
                proc.join(10)
        finally:
            for proc in procs:
                if proc.is_alive():
                    proc.terminate()
            for proc in procs:
                proc.join(10)
                if proc.is_alive():
                    proc.kill()
                    proc.join()
            # A worker stopped in the instant between creating its temporary shard and guarding it (or killed
            # after the grace period) leaves that file: it was ours, and nobody writes it any more.
            for proc in procs:
                for tmp in Path(out_dir).glob(temp_glob(pid=proc.pid)):
                    tmp.unlink(missing_ok=True)
            for q in (todo, events):
                q.cancel_join_thread()
                q.close()


# ----------------------------------------------------------------------------------------------- ray
def import_ray():
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'vimagen[ray]'") from None
    return ray


@contextmanager
def ray_session(address: str | None = None, workers: int | None = None, error: type[Exception] | None = None):
    """Ray for the block: the cluster at `address`, or a local Ray of `workers` CPUs started for it and stopped
    after it. A Ray already initialised in this process (a sweep's, a caller's) is used as it is and left running.
    Raises `error` (GenerationError by default) in one line when Ray cannot start or join."""
    ray = import_ray()
    started = not ray.is_initialized()
    if started:
        try:
            if address:
                ray.init(address=address, log_to_driver=False, logging_level=logging.WARNING)
            else:
                ray.init(num_cpus=workers or default_workers(), include_dashboard=False, log_to_driver=False,
                         logging_level=logging.WARNING)
        except (ConnectionError, RuntimeError, TimeoutError) as err:
            where = f"the Ray cluster at {address}" if address else "a local Ray"
            raise (error or GenerationError)(f"cannot start on {where}: {str(err).splitlines()[0]}") from None
    try:
        yield ray
    finally:
        if started:
            ray.shutdown()


@dataclass(frozen=True)
class TaskDone:
    """A Ray task of `ray_map` finished: its item and what the function returned."""

    item: Any
    value: Any


class TaskFailed(Exception):
    """A Ray task of `ray_map` raised: its item and the worker's own exception."""

    def __init__(self, item, cause: BaseException):
        super().__init__(f"{type(cause).__name__}: {str(cause).splitlines()[0] if str(cause) else ''}")
        self.item, self.cause = item, cause


@dataclass(frozen=True)
class _Returned:
    value: Any


def _streamed(fn: Callable, item, *args) -> Iterator:
    """The Ray task of `ray_map`: what `fn` yields, then what it returns."""
    value = yield from fn(item, *args)
    yield _Returned(value)


def ray_map(fn: Callable, items: list, *args) -> Iterator:
    """`fn(item, *args)`, a generator such as iter_unit, as one Ray task (one CPU) per item, in an initialised Ray
    (`ray_session`).

    Yields what the tasks yield as it comes (Ray's streaming generator tasks: no queue actor to start) and a
    `TaskDone` with what `fn` returned as each task finishes. A task that raises stops the map with TaskFailed;
    closing the generator (or any stop) cancels the tasks still running."""
    import ray

    task = ray.remote(num_cpus=1, max_retries=2)(_streamed)
    running = {task.remote(fn, item, *args): item for item in items}
    try:
        while running:
            ready, _ = ray.wait(list(running), num_returns=1, timeout=0.25)
            for stream in ready:
                item = running[stream]
                try:
                    event = ray.get(next(stream))
                except StopIteration:  # cannot come before _Returned; a stream that ends is done all the same
                    running.pop(stream)
                    continue
                except Exception as err:  # RayTaskError wraps the worker's exception
                    running.pop(stream)
                    raise TaskFailed(item, getattr(err, "cause", None) or err) from None
                if isinstance(event, _Returned):
                    running.pop(stream)
                    yield TaskDone(item, event.value)
                else:
                    yield event
    finally:
        for stream in running:
            ray.cancel(stream, force=True)


class RayBackend:
    """Every unit a Ray task (one CPU each) on the cluster at `address`, or on a local Ray of `workers` CPUs
    started for the run (and stopped after it). A Ray already initialised in this process is used as it is."""

    def __init__(self, address: str | None = None, workers: int | None = None):
        self.address = address
        self.workers = workers or default_workers()

    def run(self, units: list[WorkUnit], out_dir: Path, config: GenerationConfig) -> Iterator:
        with ray_session(self.address, self.workers), closing(ray_map(_ray_unit, units, config)) as events:
            try:
                for event in events:
                    if isinstance(event, TaskDone):
                        result, data = event.value
                        write_bytes_atomic(Path(out_dir) / event.item.shard_name, data, fsync=True)
                        yield result
                    else:
                        yield event
            except TaskFailed as err:
                raise GenerationError(f"ray task for {err.item.shard_name} failed: {err}") from None


_RAY_WORLD: World | None = None  # one per Ray worker process, kept across its tasks


def _ray_unit(unit: WorkUnit, config: GenerationConfig) -> Iterator:
    """One unit as a Ray task: its events, then (UnitResult, the shard's bytes)."""
    global _RAY_WORLD
    if _RAY_WORLD is None:
        _RAY_WORLD = World()
    with tempfile.TemporaryDirectory(prefix="vimagen-ray-") as tmp:
        result = yield from iter_unit(unit, Path(tmp), config, _RAY_WORLD)
        return result, (Path(tmp) / unit.shard_name).read_bytes()


RAY_CONNECT_SECONDS = 25.0
_RAY_PROBE = "import logging, sys, ray; ray.init(address=sys.argv[1], logging_level=logging.ERROR); ray.shutdown()"


def check_ray_address(address: str | None, timeout: float = RAY_CONNECT_SECONDS) -> None:
    """Refuse a Ray address where no cluster answers, within `timeout` seconds and before the run writes
    anything: ray.init itself retries for minutes. A port that refuses fails at once; anything else is tried
    by a child process that joins the cluster and leaves."""
    import subprocess
    import sys

    if not address or address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"--ray-address {address!r} is not host:port or ray://host:port")
    fix = ("start one with `ray start --head` and give the address it prints, or leave --ray-address out to "
           "start a local Ray")
    try:
        socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout).close()
    except OSError as err:
        why = "no answer" if isinstance(err, TimeoutError) else (err.strerror or str(err)).lower()
        raise ValueError(f"--ray-address {address}: cannot reach a Ray cluster there ({why}); {fix}") from None
    try:
        probe = subprocess.run([sys.executable, "-c", _RAY_PROBE, address], capture_output=True, text=True,
                               timeout=timeout)
    except subprocess.TimeoutExpired:
        raise ValueError(f"--ray-address {address}: no Ray cluster answered within {timeout:.0f} s; {fix}") from None
    if probe.returncode != 0:
        lines = [ln for ln in probe.stderr.splitlines() if ln.strip()]
        why = lines[-1].strip() if lines else f"exit code {probe.returncode}"
        raise ValueError(f"--ray-address {address}: not a Ray cluster that can be joined ({why}); {fix}")


def check_backend(name: str, workers: int | None = None, ray_address: str | None = None) -> None:
    """The checks of --backend, --workers and --ray-address that every command running on a backend makes before
    it writes anything (Ray installed, its address answering). Raises ValueError in one line."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    if ray_address and name != "ray":
        raise ValueError("--ray-address needs --backend ray")
    if workers is not None and workers < 1:
        raise ValueError(f"--workers must be at least 1 (got {workers})")
    if name == "ray":
        import_ray()
        check_ray_address(ray_address)


def make_backend(name: str, workers: int | None = None, ray_address: str | None = None):
    check_backend(name, workers, ray_address)
    if name == "ray":
        return RayBackend(ray_address, workers)
    return LocalBackend(workers)
