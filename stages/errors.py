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
