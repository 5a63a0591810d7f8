"""The lead-in (paper section 4.1, fig. 4): a hypothetical trajectory onto the input's start.

A car cannot appear on the input already at its speed and heading; the lead-in brings it there
from rest (or from a given speed). It ends at the input's first point with the input's heading,
speed and curvature, so position, tangent and curvature are continuous at the join: backwards from
the join the curvature ramps linearly to zero (a clothoid) and the path continues straight, while
the speed falls at a constant deceleration to the initial speed, before which the car stands (or
rolls at that speed) for ``settle_s`` so the suspension has settled when the drive starts.
"""
from __future__ import annotations

import math

import numpy as np
from pydantic import NonNegativeFloat, PositiveFloat

from stages.config import stage_config
from stages.trajectory import Trajectory

CURVATURE_RAMP_S = 1.0
"""The start curvature is reached over the last second (at the start speed) of the lead-in."""
MIN_RAMP_M = 2.0


@stage_config
class LeadIn:
    """How the car gets onto the input's start."""

    accel_m_s2: PositiveFloat = 1.5
    """Constant acceleration from the initial speed to the input's start speed."""
    settle_s: NonNegativeFloat = 1.0
    """Time at the initial speed before accelerating."""
    initial_speed_m_s: NonNegativeFloat = 0.0
    """Speed the car starts with; clipped to the input's start speed."""


def start_curvature_1_m(traj: Trajectory) -> float:
    """Curvature at the input's start (1/m, > 0 turning left), from its first moving samples."""
    n = min(len(traj), 5)
    if n < 3 or traj.speed[0] < 0.5:
        return 0.0
    yaw_rate = np.polyfit(traj.t_s[:n] - traj.t_s[0], traj.yaw[:n], 1)[0]
    return float(yaw_rate / traj.speed[0])


def _speeds(traj: Trajectory, cfg: LeadIn) -> tuple[float, float]:
    """Speed at the input's start and the lead-in's initial speed (never above it)."""
    v1 = float(max(traj.speed[0], 0.0))
    return v1, min(cfg.initial_speed_m_s, v1)


def lead_in_duration_s(traj: Trajectory, cfg: LeadIn) -> float:
    """How long the lead-in onto ``traj`` lasts (before rounding to whole control steps)."""
    v1, v0 = _speeds(traj, cfg)
    return (v1 - v0) / cfg.accel_m_s2 + cfg.settle_s


def lead_in(traj: Trajectory, cfg: LeadIn, dt_s: float) -> Trajectory:
    """The lead-in samples every ``dt_s`` up to (not including) the input's first sample.

    Its duration is a whole number of ``dt_s`` so a clock started at its beginning hits the input's
    first time exactly.
    """
    v1, v0 = _speeds(traj, cfg)
    accel_s = (v1 - v0) / cfg.accel_m_s2
    steps = math.ceil(lead_in_duration_s(traj, cfg) / dt_s - 1e-9)
    settle_s = steps * dt_s - accel_s
    tau = dt_s * np.arange(steps, 0, -1)  # time before the join
    in_accel = tau <= accel_s
    # distance before the join travelled in the remaining time (constant acceleration, then v0)
    accel_length = v1 * accel_s - cfg.accel_m_s2 * accel_s**2 / 2
    sigma = np.where(
        in_accel, v1 * tau - cfg.accel_m_s2 * tau**2 / 2, accel_length + v0 * (tau - accel_s)
    )
    speed = np.where(in_accel, v1 - cfg.accel_m_s2 * tau, v0)
    total = accel_length + v0 * settle_s
    heading, x, y = _backwards_clothoid(traj, sigma, max(total, 1e-9))
    return Trajectory(
        traj.t_s[0] - tau, x, y, np.full(steps, traj.z[0]), heading, speed
    )


def _backwards_clothoid(traj: Trajectory, sigma: np.ndarray, total_m: float):
    """Heading and position at distances ``sigma`` before the start along the lead-in path."""
    kappa0 = start_curvature_1_m(traj)
    ramp = min(total_m, max(CURVATURE_RAMP_S * traj.speed[0], MIN_RAMP_M))
    grid = np.linspace(0.0, total_m, max(int(total_m / 0.05), 2) + 1)
    kappa = kappa0 * np.clip(1 - grid / ramp, 0.0, None)
    turned = np.concatenate([[0.0], np.cumsum((kappa[1:] + kappa[:-1]) / 2 * np.diff(grid))])
    heading = traj.yaw[0] - turned
    back_x = np.concatenate([[0.0], np.cumsum(np.cos((heading[1:] + heading[:-1]) / 2) * np.diff(grid))])
    back_y = np.concatenate([[0.0], np.cumsum(np.sin((heading[1:] + heading[:-1]) / 2) * np.diff(grid))])
    return (
        np.interp(sigma, grid, heading),
        traj.x[0] - np.interp(sigma, grid, back_x),
        traj.y[0] - np.interp(sigma, grid, back_y),
    )


def with_lead_in(traj: Trajectory, cfg: LeadIn, dt_s: float) -> Trajectory:
    """The lead-in followed by the input."""
    head = lead_in(traj, cfg, dt_s)
    return Trajectory(*(np.concatenate([getattr(head, f), getattr(traj, f)]) for f in traj.__dataclass_fields__))
