"""Worker processes that never outlive the run: spawned, ended with their parent, killed on error.

A worker is spawned, not forked (a fork of a process that has run OpenCV's and COLMAP's threads
can hang). It asks the kernel to kill it when its parent dies (Linux ``PR_SET_PDEATHSIG``, so a
``kill -9`` of reenact takes its workers along); elsewhere a watchdog thread polls the parent.
Leaving the pool's block by an exception, Ctrl-C or SIGTERM included, terminates the workers
instead of waiting for their jobs; a worker ignores Ctrl-C (its parent ends it) and dies quietly
on SIGTERM, so no library's crash handler prints a stack dump.
"""
from __future__ import annotations

import ctypes
import importlib
import multiprocessing
import multiprocessing.pool
import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from typing import Iterator

PR_SET_PDEATHSIG = 1
WATCHDOG_PERIOD_S = 0.5


def _exit_if_orphaned(parent_pid: int) -> None:
    while True:
        if os.getppid() != parent_pid:
            os._exit(1)
        time.sleep(WATCHDOG_PERIOD_S)


def end_with_parent(parent_pid: int, preload: tuple[str, ...]) -> None:
    """Pool initializer: this process ends when the process that started it does, quietly."""
    for module in preload:  # before the handlers below: COLMAP's glog installs its own on import
        importlib.import_module(module)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # terminate() ends the worker without a stack dump
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    else:
        threading.Thread(target=_exit_if_orphaned, args=(parent_pid,), daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the kernel was told
        os._exit(1)


@contextmanager
def worker_pool(processes: int, preload: tuple[str, ...] = ()) -> Iterator[multiprocessing.pool.Pool]:
    """A pool of spawned workers that end with this process. ``preload`` names modules that
    install signal handlers of their own. Leaving the block normally waits for the workers;
    leaving it by an exception terminates them at once."""
    context = multiprocessing.get_context("spawn")
    parent_handler = signal.signal(signal.SIGINT, signal.SIG_IGN)  # inherited: a worker ignores Ctrl-C from birth
    try:
        pool = context.Pool(processes, initializer=end_with_parent, initargs=(os.getpid(), preload))
    finally:
        signal.signal(signal.SIGINT, parent_handler)
    try:
        yield pool
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()
