"""The target the optimised servo follows (paper section 4.2): the input moved by offsets set at
knots, one row a channel, blended between knots by smoothsteps so that a knot moves the target
only between its neighbours (:mod:`optimise` sets the knots)."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from stages.simulate.reference import Reference, build_reference
from stages.trajectory import Trajectory, from_positions


@dataclass
class Knots:
    """The target's offsets at the knots (the input's start, then each segment's middle and
    end), one row a channel: lateral (m), along (m) and the grip governor's slack (its
    threshold over the usable grip, less 1)."""

    arc_m: np.ndarray
    values: np.ndarray
    """(3, knots)."""

    @classmethod
    def zeros(cls, arc_m: np.ndarray) -> "Knots":
        return cls(arc_m, np.zeros((3, len(arc_m))))

    @property
    def lateral_m(self) -> np.ndarray:
        return self.values[0]

    @property
    def along_m(self) -> np.ndarray:
        return self.values[1]

    @property
    def governor_slack(self) -> np.ndarray:
        return self.values[2]

    def set(self, i: int, p: np.ndarray) -> None:
        """Segment ``i``'s parameters (PARAMETERS order) into its knots 2i+1 (middle) and 2i+2
        (end); the along and governor channels are halfway at the middle."""
        v, mid, end = self.values, 2 * i + 1, 2 * i + 2
        v[0, mid], v[0, end], v[1, end], v[2, end] = p
        v[1:, mid] = (v[1:, 2 * i] + v[1:, end]) / 2

    def of(self, i: int) -> np.ndarray:
        v, mid, end = self.values, 2 * i + 1, 2 * i + 2
        return np.array([v[0, mid], v[0, end], v[1, end], v[2, end]])

    def start_of(self, i: int) -> np.ndarray:
        """Segment ``i``'s start knot in the parameters' order."""
        v = self.values[:, 2 * i]
        return np.array([v[0], v[0], v[1], v[2]])

    def relative(self, i: int) -> np.ndarray:
        """Segment ``i``'s parameters less its start's: what the library stores."""
        return self.of(i) - self.start_of(i)

    def absolute(self, i: int, relative: np.ndarray) -> np.ndarray:
        return relative + self.start_of(i)


def smoothstep_blend(arc_m: np.ndarray, knot_arc_m: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Values at ``arc_m`` blended between neighbouring knots by 3u^2 - 2u^3 (C1, flat at the
    knots, and local: a knot's value acts only between its neighbours); 0 before the first knot,
    held after the last."""
    j = np.clip(np.searchsorted(knot_arc_m, arc_m, side="right") - 1, 0, len(knot_arc_m) - 2)
    span = np.maximum(knot_arc_m[j + 1] - knot_arc_m[j], 1e-9)
    u = np.clip((arc_m - knot_arc_m[j]) / span, 0.0, 1.0)
    blend = values[j] + (values[j + 1] - values[j]) * u * u * (3 - 2 * u)
    return np.where(arc_m < knot_arc_m[0], 0.0, blend)


def path_arc_m(path: Trajectory) -> np.ndarray:
    """Distance along the path's positions (what the target slides along)."""
    return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(path.x), np.diff(path.y)))])


def target_path(path: Trajectory, arc_m: np.ndarray, knots: Knots) -> Trajectory:
    """``path`` (the lead path) moved by the knots' offsets: each sample slid ``along`` its arc
    and ``lateral`` to the left of its heading; yaw and speed derived from the moved positions."""
    if not (knots.lateral_m.any() or knots.along_m.any()):
        return path
    along = smoothstep_blend(arc_m, knots.arc_m, knots.along_m)
    lateral = smoothstep_blend(arc_m, knots.arc_m, knots.lateral_m)
    s = np.maximum.accumulate(np.clip(arc_m + along, 0.0, arc_m[-1]))  # never backwards along the path
    x, y, yaw = (np.interp(s, arc_m, a) for a in (path.x, path.y, path.yaw))
    moved = from_positions(path.t_s, x - lateral * np.sin(yaw), y + lateral * np.cos(yaw), path.z)
    # at a standstill the derived heading is noise: keep the path's own
    still = path.speed < 0.5
    return replace(moved, yaw=np.where(still, path.yaw, moved.yaw), speed=np.where(still, path.speed, moved.speed))


def target_reference(path: Trajectory, arc_m: np.ndarray, knots: Knots, wheelbase_m: float, dt_s: float) -> Reference:
    """The reference the servo follows: :func:`target_path` resampled, with the knots' grip
    governor threshold where one is raised."""
    ref = build_reference(target_path(path, arc_m, knots), wheelbase_m, dt_s)
    if not knots.governor_slack.any():
        return ref
    slack = smoothstep_blend(np.interp(ref.t_s, path.t_s, arc_m), knots.arc_m, knots.governor_slack)
    return replace(ref, governor_share=1.0 + slack)
