"""Video containers through OpenCV: the frame table (index, container timestamp) and frames."""
from __future__ import annotations

import queue
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, TypeVar

import cv2
import numpy as np

from stages.errors import InputError

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class VideoInfo:
    width: int
    height: int
    nominal_fps: float
    t_s: np.ndarray
    """Presentation time of every decoded frame from the container, seconds from the first frame."""
    frames_declared: int
    """Frames the container's header declares (0 when it does not say); more than decode is damage."""


def open_video(path: Path) -> cv2.VideoCapture:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.stat().st_size == 0:
        raise InputError(path, "zero-length video file")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(path, "not a video OpenCV can read")
    return capture


def read_video_info(path: Path, progress: Callable[[Iterable, int], Iterable] = lambda it, n: it) -> VideoInfo:
    """Scan the container once for every frame's timestamp (frames are grabbed, not decoded to RGB)."""
    capture = open_video(path)
    try:
        width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
        fps = float(capture.get(cv2.CAP_PROP_FPS))
        expected = int(capture.get(cv2.CAP_PROP_FRAME_COUNT))
        stamps_ms = []
        for _ in progress(iter(capture.grab, False), max(expected, 0)):
            stamps_ms.append(capture.get(cv2.CAP_PROP_POS_MSEC))
    finally:
        capture.release()
    if not stamps_ms:
        raise InputError(path, "no decodable video frames")
    t_s = np.asarray(stamps_ms) / 1000.0
    if len(t_s) > 1 and not np.all(np.diff(t_s) > 0):
        # Some containers give no usable timestamps; fall back to the nominal frame rate.
        if fps <= 0:
            raise InputError(path, "video has neither increasing frame timestamps nor a frame rate")
        t_s = np.arange(len(t_s)) / fps
    return VideoInfo(width, height, fps, t_s - t_s[0], max(expected, 0))


def iter_frames(path: Path, gray: bool = False) -> Iterator[np.ndarray]:
    """Decode every frame (BGR, or grayscale when ``gray``)."""
    capture = open_video(path)
    try:
        while True:
            ok, frame = capture.read()
            if not ok:
                return
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if gray else frame
    finally:
        capture.release()


@contextmanager
def prefetched(items: Iterable[T], prepare: Callable[[T], R], depth: int = 4) -> Iterator[Iterator[tuple[T, R]]]:
    """``with prefetched(items, prepare) as pairs``: ``(item, prepare(item))`` in order, made up
    to ``depth`` items ahead in a background thread.

    OpenCV releases the GIL, so decoding and per-frame work that needs nothing from the consumer
    (corner detection) run on the second core beside it; the results are those of a plain loop.
    An error in the thread is raised in the loop; leaving the block, by an error too, stops the
    thread before the interpreter can end under it."""
    ready: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()
    done = object()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                ready.put(entry, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put((item, prepare(item))):
                    return
            put(done)
        except BaseException as error:  # handed to the consumer, raised there
            put(error)

    def consume() -> Iterator[tuple[T, R]]:
        while (entry := ready.get()) is not done:
            if isinstance(entry, BaseException):
                raise entry
            yield entry

    worker = threading.Thread(target=produce, name="prefetch", daemon=True)
    worker.start()
    try:
        yield consume()
    finally:
        stop.set()
        worker.join()
