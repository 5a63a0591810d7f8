"""Records whose fields are arrays of one row per sample (GPS fixes, a trajectory, keyframe poses)."""
from __future__ import annotations

from dataclasses import fields
from typing import TypeVar

import numpy as np

Self = TypeVar("Self", bound="Columns")


class Columns:
    """Mixin for a dataclass of equal-length arrays: its row count and a selection of rows."""

    def __len__(self) -> int:
        return len(getattr(self, fields(self)[0].name))

    def take(self: Self, rows: np.ndarray) -> Self:
        """The rows ``rows`` (indices or a mask) of every field, as a record of the same type."""
        return type(self)(*(getattr(self, f.name)[rows] for f in fields(self)))
