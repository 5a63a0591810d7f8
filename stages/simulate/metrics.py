"""How closely a simulated run followed its reference: position, timing and lateral acceleration."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.trajectory import Trajectory

TIMING_MIN_SPEED_M_S = 1.0
"""Timing error counts only where the reference moves at least this fast: below it a millimetre of
position error reads as a large time offset, and the position error already bounds it."""


@dataclass(frozen=True)
class TrackingErrors:
    """Errors of the simulated reference point against the time-synchronised input (metres, s)."""

    rms_m: float
    """RMS horizontal distance between simulated and input position at the same time."""
    max_m: float
    max_at_t_s: float
    cross_track_rms_m: float
    """RMS of the error's component across the input's heading (the path error alone)."""
    timing_rms_s: float
    """RMS along-track error divided by the input's speed, while it moves."""
    timing_max_s: float


def tracking_errors(
    t_s: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    ref_x: np.ndarray,
    ref_y: np.ndarray,
    ref_yaw: np.ndarray,
    ref_speed: np.ndarray,
) -> TrackingErrors:
    """Errors of a simulated path ``x, y`` against the reference sampled at the same times."""
    ex, ey = ref_x - x, ref_y - y
    distance = np.hypot(ex, ey)
    along = ex * np.cos(ref_yaw) + ey * np.sin(ref_yaw)
    across = -ex * np.sin(ref_yaw) + ey * np.cos(ref_yaw)
    moving = ref_speed >= TIMING_MIN_SPEED_M_S
    timing = along[moving] / ref_speed[moving]
    worst = int(np.argmax(distance))
    return TrackingErrors(
        rms_m=float(np.sqrt(np.mean(distance**2))),
        max_m=float(distance[worst]),
        max_at_t_s=float(t_s[worst]),
        cross_track_rms_m=float(np.sqrt(np.mean(across**2))),
        timing_rms_s=float(np.sqrt(np.mean(timing**2))) if timing.size else 0.0,
        timing_max_s=float(np.abs(timing).max(initial=0.0)),
    )


def errors_against(simulated: Trajectory, traj: Trajectory) -> TrackingErrors:
    """Errors of a simulated path against the input ``traj`` at the input's own samples.

    The input's samples are the yardstick, not a resampling of them; those after the simulated
    run's end are left out.
    """
    timed = traj.t_s <= simulated.t_s[-1]
    t_s = traj.t_s[timed]
    return tracking_errors(
        t_s, np.interp(t_s, simulated.t_s, simulated.x), np.interp(t_s, simulated.t_s, simulated.y),
        traj.x[timed], traj.y[timed], traj.yaw[timed], traj.speed[timed],
    )  # fmt: skip
