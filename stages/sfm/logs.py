"""COLMAP's (glog) log routed into the stage folder instead of the terminal."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import pycolmap


@contextmanager
def colmap_log(path: Path) -> Iterator[None]:
    """Send COLMAP's (glog) messages to ``path`` instead of the terminal.

    Only the INFO file is written (it holds every severity); glog names files by base, time and
    process, so WARNING and ERROR files with the same base would collide with it.
    """
    levels = (pycolmap.logging.INFO, pycolmap.logging.WARNING, pycolmap.logging.ERROR)
    saved = pycolmap.logging.logtostderr, pycolmap.logging.alsologtostderr, pycolmap.logging.stderrthreshold
    pycolmap.logging.logtostderr = pycolmap.logging.alsologtostderr = False
    pycolmap.logging.stderrthreshold = 3  # FATAL only
    for level, base in zip(levels, (str(path) + ".", "", "")):
        pycolmap.logging.set_log_destination(level, base)
    try:
        yield
    finally:
        for level in levels:
            pycolmap.logging.set_log_destination(level, "")  # close the file; a rerun opens its own
        pycolmap.logging.logtostderr, pycolmap.logging.alsologtostderr, pycolmap.logging.stderrthreshold = saved
