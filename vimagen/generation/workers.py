"""The local worker process: takes units from a queue, runs them with its own World, reports on another queue.

Spawned, not forked (the parent runs the progress display's thread). A worker ignores Ctrl-C, which the parent
handles by terminating it; SIGTERM makes it exit through its `finally` blocks, so no temporary shard is left; on
Linux it dies with the parent (PR_SET_PDEATHSIG), so `kill -9` of the parent leaves no worker writing into an
output that is being resumed. Importing the vimagen package silences PyBullet's build banner, which would cut
through the progress display.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys
import traceback
from dataclasses import dataclass

FORKSERVER_PARENT = "VIMAGEN_FORKSERVER_PARENT"  # environment: the pid convert's forkserver dies with


@dataclass(frozen=True)
class WorkerFailed:
    """A worker's exception; an OSError travels as its parts, raised again in the parent."""

    worker: int
    message: str
    errno: int | None = None
    strerror: str | None = None
    filename: str | None = None


def main(index: int, parent: int, todo, events, out_dir: str, config: dict) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # until the world exists nothing can be half-written
    _die_with_parent(parent)
    # Imported here, past prctl: converters/pool.py imports this module for FORKSERVER_PARENT alone and must stay
    # light, and a worker that outlives its parent must not get as far as building a world.
    from pathlib import Path

    from vimagen.generation.generate import iter_unit
    from vimagen.generation.job import GenerationError, drive
    from vimagen.recorder import GenerationConfig
    from vimagen.sim.world import World

    config = GenerationConfig(**{**config, "tasks": tuple(config["tasks"])})
    world = World()
    signal.signal(signal.SIGTERM, _sigterm)  # from here a stop leaves through the shard writer's cleanup
    try:
        while (unit := todo.get()) is not None:
            events.put(drive(iter_unit(unit, Path(out_dir), config, world, index), events.put))
    except SystemExit:
        raise
    except OSError as err:  # storage (full, read-only, the cache): the parent says it in one line
        signal.signal(signal.SIGTERM, signal.SIG_DFL)  # nothing is half-written now; the parent's stop is quiet
        events.put(WorkerFailed(index, str(err), err.errno, err.strerror, err.filename))
    except BaseException as err:  # reported to the parent, which stops the run
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        if not isinstance(err, GenerationError):
            traceback.print_exc()  # the worker shares the parent's stderr
        events.put(WorkerFailed(index, str(err) if isinstance(err, GenerationError) else
                                f"{type(err).__name__}: {err}"))
    finally:
        # Past here nothing is half-written: a SIGTERM while the world closes or the interpreter shuts down
        # simply ends the process (raising inside PyBullet's teardown would print "Exception ignored").
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        world.close()


def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before prctl
        os._exit(1)


def _sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)
