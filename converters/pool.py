"""The convert pool's start: its context and its workers' set-up. This module imports nothing heavy, so that
`vimagen convert` starts the forkserver before it imports the converters itself: the two imports (about 1.8 s
each, `datasets` most of it) then run side by side instead of one after the other.

Pool workers are forked from a forkserver that imported the converters once (issue 17), so start-up does not grow
with the workers as it did when each spawned worker imported them itself; a plain fork of the caller would copy
its threads, locks and signal handlers. Without a forkserver (not POSIX) they are spawned.
"""
from __future__ import annotations

import multiprocessing
import os

START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
PRELOAD = ["converters.forkserver", "converters.convert"]  # the first makes the forkserver die with its parent


def pool_context(start: bool = False):
    """The pool's context; with `start`, its forkserver is started now, so that its imports overlap what the
    caller does meanwhile (the first worker is forked only once they are done)."""
    context = multiprocessing.get_context(START_METHOD)
    if START_METHOD == "forkserver":
        from vimagen.generation.workers import FORKSERVER_PARENT

        os.environ[FORKSERVER_PARENT] = str(os.getpid())  # whom the forkserver dies with (it may start now)
        context.set_forkserver_preload(PRELOAD)
        if start:
            from multiprocessing import forkserver

            forkserver.ensure_running()
    return context


def worker_init(parent: int) -> None:
    """Pool workers die with the parent, so a killed convert leaves no worker writing into its output; they leave
    SIGINT to the parent (spawned, they take SIGTERM's default action: the pool terminates them so). A worker of
    the forkserver dies with the forkserver, which leaves as soon as `parent` is gone (its pipe from the parent
    closes); one started after `parent` died leaves at once."""
    import signal

    from vimagen.generation.workers import _die_with_parent

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _die_with_parent(os.getppid())  # the process that forked this one: `parent`, or the forkserver
    if os.getppid() != parent:
        try:
            os.kill(parent, 0)
        except ProcessLookupError:
            os._exit(1)
