"""COLMAP's (glog) log routed into the stage folder instead of the terminal."""
from __future__ import annotations

import os
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import pycolmap

STDERR_FLAGS = ("logtostderr", "alsologtostderr", "stderrthreshold")
"""glog's flags that decide which messages reach stderr."""


@contextmanager
def _stderr_flags_kept() -> Iterator[None]:
    """glog's stderr flags as they are now, put back when the block ends."""
    saved = {name: getattr(pycolmap.logging, name) for name in STDERR_FLAGS}
    try:
        yield
    finally:
        for name, value in saved.items():
            setattr(pycolmap.logging, name, value)


@contextmanager
def colmap_log(path: Path) -> Iterator[None]:
    """Send COLMAP's (glog) messages to ``path`` instead of the terminal.

    Only the INFO file is written (it holds every severity); glog names files by base, time and
    process, so WARNING and ERROR files with the same base would collide with it.
    """
    levels = (pycolmap.logging.INFO, pycolmap.logging.WARNING, pycolmap.logging.ERROR)
    with _stderr_flags_kept():
        pycolmap.logging.logtostderr = pycolmap.logging.alsologtostderr = False
        pycolmap.logging.stderrthreshold = 3  # FATAL only
        for level, base in zip(levels, (str(path) + ".", "", "")):
            pycolmap.logging.set_log_destination(level, base)
        try:
            yield
        finally:
            for level in levels:
                pycolmap.logging.set_log_destination(level, "")  # close the file; a rerun opens its own


@contextmanager
def option_manager_quieted() -> Iterator[None]:
    """Inside :func:`colmap_log`, around a pycolmap call that builds a COLMAP ``OptionManager``
    (``bundle_adjustment`` does): its constructor resets glog to log to stderr as well as to the
    file, so the call's messages would reach the terminal, and so would every later one.

    Whatever the process writes to its stderr during the call is dropped (glog writes the same
    lines to the log file), and glog's flags are put back when the call returns.
    """
    sys.stderr.flush()  # what Python wrote before the call still reaches the terminal
    terminal = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        with _stderr_flags_kept():
            yield
    finally:
        os.dup2(terminal, 2)
        os.close(terminal)
