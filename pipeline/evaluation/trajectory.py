"""Trajectory error against ground truth: absolute (ATE), relative over a time step (RPE), yaw
and speed.

Planar road-vehicle metrics (x, y, yaw), vectorised numpy. Not evo (1.38): it brings
matplotlib, pandas, seaborn and rosbags for what here is four formulas, its RPE steps by
frames or metres rather than seconds, it has no speed error, and its usual workflow aligns
trajectories, whereas here the error must be *absolute* (GPS fixes the frame).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.geometry import wrap_angle

MOVING_M_S = 0.5
"""Yaw is scored only above this true speed: at a standstill heading comes from nothing moving."""


@dataclass(frozen=True)
class TrajectoryErrors:
    ate_m: float
    """RMS horizontal position error, no alignment (the absolute error a map user sees)."""
    rpe_m: float
    """RMS error of the horizontal displacement over ``rpe_step_s``, in the true vehicle frame."""
    yaw_rms_deg: float
    """RMS heading error while the true speed exceeds :data:`MOVING_M_S`."""
    speed_rms_m_s: float
    rpe_step_s: float


def rms(x: np.ndarray) -> float:
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x**2))) if x.size else float("nan")


def relative_displacements(t_s, xy, yaw_rad, step_s: float) -> np.ndarray:
    """Displacement from each sample to the sample ``step_s`` later, in the frame of the first.

    RPE_i = R(yaw_i)^T (p(t_i + step) - p(t_i)), the translational relative pose error of
    Sturm et al. (2012) restricted to the plane; samples whose partner lies past the end are dropped.
    """
    later = t_s + step_s
    keep = later <= t_s[-1]
    p_later = np.column_stack([np.interp(later[keep], t_s, xy[:, i]) for i in range(2)])
    d = p_later - xy[keep]
    c, s = np.cos(yaw_rad[keep]), np.sin(yaw_rad[keep])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


def trajectory_errors(est: dict, truth: dict, rpe_step_s: float = 1.0) -> TrajectoryErrors:
    """Errors of ``est`` against ``truth``, both mappings with t_s, x, y, yaw, speed arrays.

    Truth is interpolated linearly onto the estimate's times (yaw unwrapped first); estimate
    samples outside the truth's time span are ignored.
    """
    t = np.asarray(est["t_s"], float)
    t_true = np.asarray(truth["t_s"], float)
    inside = (t >= t_true[0]) & (t <= t_true[-1])
    t = t[inside]
    true = {k: np.interp(t, t_true, np.unwrap(truth[k]) if k == "yaw" else truth[k]) for k in ("x", "y", "yaw", "speed")}
    xy_est = np.column_stack([est["x"], est["y"]])[inside]
    xy_true = np.column_stack([true["x"], true["y"]])
    yaw_est = np.asarray(est["yaw"], float)[inside]
    rpe = relative_displacements(t, xy_est, yaw_est, rpe_step_s) - relative_displacements(
        t, xy_true, true["yaw"], rpe_step_s
    )
    moving = true["speed"] > MOVING_M_S
    return TrajectoryErrors(
        ate_m=rms(np.linalg.norm(xy_est - xy_true, axis=1)),
        rpe_m=rms(np.linalg.norm(rpe, axis=1)),
        yaw_rms_deg=float(np.degrees(rms(wrap_angle(yaw_est - true["yaw"])[moving]))),
        speed_rms_m_s=rms(np.asarray(est["speed"], float)[inside] - true["speed"]),
        rpe_step_s=rpe_step_s,
    )
