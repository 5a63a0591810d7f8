"""The one error type a user sees: a bad input, named by file and problem."""
from __future__ import annotations

import signal
from pathlib import Path


class InputError(Exception):
    """A user-facing input fault: the CLI prints ``<path>: <problem>`` and exits non-zero."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: unwinds like KeyboardInterrupt, so staged outputs are discarded
    and nothing half-written is left, but is not caught by ``except Exception``."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"interrupted by {signal.Signals(self.signum).name}")


def interruption(exc: BaseException) -> Interrupted | None:
    """The :class:`Interrupted` behind ``exc``, if a signal is what ended the work. A signal handler
    runs at the next Python call, and a C extension that makes one without checking it (numba's
    boxing of a compiled function's arrays calls its unpickler) returns with the exception still
    set: Python then raises a SystemError whose cause is the interruption."""
    while isinstance(exc, SystemError) and exc.__cause__ is not None:
        exc = exc.__cause__
    return exc if isinstance(exc, Interrupted) else None
