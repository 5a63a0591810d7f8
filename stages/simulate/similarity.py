"""How alike a simulated segment is to its input (paper section 4.2: delta_S and delta_T).

The paper leaves both measures open; here they are scores in (0, 1], 1 for a perfect match,
each a decaying exponential of absolute errors over a tolerance, so that the paper's threshold of
0.9 reads as an error of about a tenth of the tolerance (exp(-0.105) = 0.9):

* curve similarity (delta_S) of a segment: ``exp(-rms_m / CURVE_TOLERANCE_M)``, with ``rms_m``
  the RMS horizontal distance between the simulated and the input position at the input's own
  times within the segment. Timing is in it: a car on the path but late is as far off as one
  beside it. 0.9 means 0.105 m RMS with the 1 m tolerance: a tenth of the room a car has in a lane.
* transition similarity (delta_T) between a segment's simulated end and the input at that time
  (the next segment's start): ``exp(-(d / TRANSITION_DISTANCE_M + |dpsi| / TRANSITION_HEADING_RAD
  + |1 - v_sim / v_in| / TRANSITION_SPEED_SHARE))``. 0.9 is reached by any one of 0.1 m, 3 degrees
  or 5 % of speed alone.

The absolute errors are always reported beside the scores (:class:`SegmentErrors`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.geometry import wrap_angle
from stages.trajectory import Trajectory

CURVE_TOLERANCE_M = 1.0
TRANSITION_DISTANCE_M = 1.0
TRANSITION_HEADING_RAD = 0.5
TRANSITION_SPEED_SHARE = 0.5
MIN_SPEED_M_S = 0.5
"""Below this an end speed ratio says nothing (a standstill): it counts as 1."""


@dataclass(frozen=True)
class SegmentErrors:
    """Absolute errors of a simulated segment against its input (metres, seconds, radians)."""

    rms_m: float
    max_m: float
    timing_rms_s: float
    """RMS along-track error over the input's speed, where it moves."""
    end_distance_m: float
    end_heading_rad: float
    """Simulated minus input heading at the segment's end."""
    end_speed_ratio: float
    """Simulated over input speed at the segment's end (1 at a standstill)."""


def segment_errors(simulated: Trajectory, target: Trajectory) -> SegmentErrors:
    """Errors of ``simulated`` (a run covering the segment) against the input samples ``target``."""
    x, y, yaw, speed = (np.interp(target.t_s, simulated.t_s, getattr(simulated, c)) for c in ("x", "y", "yaw", "speed"))
    ex, ey = target.x - x, target.y - y
    distance = np.hypot(ex, ey)
    moving = target.speed >= 1.0
    along = ex * np.cos(target.yaw) + ey * np.sin(target.yaw)
    end_v = float(target.speed[-1])
    return SegmentErrors(
        rms_m=float(np.sqrt(np.mean(distance**2))),
        max_m=float(distance.max()),
        timing_rms_s=float(np.sqrt(np.mean((along[moving] / target.speed[moving]) ** 2))) if moving.any() else 0.0,
        end_distance_m=float(distance[-1]),
        end_heading_rad=float(wrap_angle(yaw[-1] - target.yaw[-1])),
        end_speed_ratio=float(speed[-1] / end_v) if end_v >= MIN_SPEED_M_S else 1.0,
    )


def curve_similarity(e: SegmentErrors) -> float:
    """delta_S of a segment (module docstring)."""
    return float(np.exp(-e.rms_m / CURVE_TOLERANCE_M))


def transition_similarity(e: SegmentErrors) -> float:
    """delta_T at a segment's end (module docstring)."""
    cost = (
        e.end_distance_m / TRANSITION_DISTANCE_M
        + abs(e.end_heading_rad) / TRANSITION_HEADING_RAD
        + abs(1.0 - e.end_speed_ratio) / TRANSITION_SPEED_SHARE
    )
    return float(np.exp(-cost))
