"""Worker processes that die with their parent.

A worker blocked on its pipe does not notice its parent's death by itself:
after ``kill -9`` of ``arl train`` its env copies would wait on a socket
forever. :func:`die_with_parent`, called first thing in a worker, prevents it:

* on Linux the kernel sends the worker SIGKILL when its parent dies
  (``prctl(PR_SET_PDEATHSIG)``, through ctypes), and a parent that died
  before the call is caught by comparing ``getppid()`` with the parent's pid;
* elsewhere (or if prctl fails) a daemon thread waits on the parent's
  sentinel (closed by the kernel when the parent exits) or, without one, checks
  the parent's pid once a second, and ends the process when the parent is gone.

A worker holds nothing to save (the training process owns the checkpoint), so
it ends at once, without clean-up.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time

#: linux/prctl.h
PR_SET_PDEATHSIG = 1


def _parent_pid() -> int:
    parent = multiprocessing.parent_process()   # recorded before the fork: the pid that started us
    return parent.pid if parent is not None and parent.pid else os.getppid()


def _set_death_signal() -> bool:
    """Ask the Linux kernel for SIGKILL when the parent dies; False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent_pid: int) -> None:
    parent = multiprocessing.parent_process()
    sentinel = getattr(parent, "sentinel", None)
    if sentinel is not None:
        try:
            multiprocessing.connection.wait([sentinel])   # returns when the parent's end closes
        except OSError:
            pass
        else:
            os._exit(1)
    while os.getppid() == parent_pid:
        time.sleep(1.0)
    os._exit(1)


def die_with_parent() -> None:
    """End this process when the process that started it dies (call it first thing in a worker)."""
    parent_pid = _parent_pid()
    if not _set_death_signal():
        threading.Thread(target=_watch_parent, args=(parent_pid,), name="parent-watch", daemon=True).start()
    if os.getppid() != parent_pid:   # the parent died before the death signal was armed
        os._exit(1)
