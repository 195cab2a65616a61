"""Imported first by the convert pool's forkserver (pool.PRELOAD), and nowhere else: from here the forkserver
dies with the process that started it ($VIMAGEN_FORKSERVER_PARENT, set by pool.pool_context), even while it is
still importing the converters (its own watch on that process begins only after its imports), and leaves at once
if that process is already gone. Its workers die with it in turn (pool.worker_init)."""
import os

from vimagen.generation.workers import FORKSERVER_PARENT, _die_with_parent

_die_with_parent(int(os.environ.get(FORKSERVER_PARENT) or os.getppid()))
