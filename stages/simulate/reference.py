"""The trajectory to follow, resampled on the controller's clock.

The input gives the reference point (the rear-axle centre on the ground). The rear axle of a car
that rolls without side-slip moves along its heading, and the front-axle centre sits one
wheelbase ahead of it, so from the input follows the path the front axle must take: steering the
front axle onto that path (which it can follow directly, its wheels point where it goes) makes the
rear axle trail onto the input. Everything a controller needs per control step is computed here
once, vectorised, so the control loop only indexes arrays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator, make_smoothing_spline

from stages.trajectory import Trajectory

END_PAD_S = 2.0
"""Straight continuation past the input's end, so look-ahead targets near the end exist."""
MOVING_M_S = 0.05
NOISE_FLOOR = {"x": 0.002, "y": 0.002, "z": 0.002, "yaw": 0.001}
"""Sample noise (m, rad) above which a column is smoothed before it is tracked."""
SMOOTHING_CUTOFF_HZ = 1.0
"""Where a noisy column is smoothed, motion above this frequency is taken for noise."""


def sample_noise(values: np.ndarray) -> float:
    """Robust estimate of white noise on a smooth signal, from its third differences.

    A car's motion changes little in its third difference between samples (jerk * dt^3 is a
    fraction of a millimetre at 30 Hz); white noise of std s gives third differences of std
    s * sqrt(20), whose median absolute value is 0.6745 times that.
    """
    if len(values) < 8:
        return 0.0
    return float(np.median(np.abs(np.diff(values, 3))) / 0.6745 / math.sqrt(20))


def denoised(traj: Trajectory) -> Trajectory:
    """The trajectory with noisy columns replaced by a smoothing spline cutting off at 1 Hz.

    Measured positions jitter by centimetres from sample to sample; a car cannot follow that, and
    steering at a target a metre ahead turns it into steering chatter that saturates the steering
    rate and throws the car off (5 cm of noise did). A cubic smoothing spline with penalty
    ``lam`` passes ``1 / (1 + lam * dt * omega^4)`` of a frequency ``omega``; ``lam`` is set for
    half at SMOOTHING_CUTOFF_HZ, which keeps a car's own manoeuvres (well below 1 Hz) intact. Clean
    columns (noise under NOISE_FLOOR) are kept as they are; the tracking errors are still measured
    against the input as given.
    """
    dt_s = float(np.median(np.diff(traj.t_s)))
    lam = 1.0 / ((2 * math.pi * SMOOTHING_CUTOFF_HZ) ** 4 * dt_s)
    columns = {}
    for name, floor in NOISE_FLOOR.items():
        values = getattr(traj, name)
        if sample_noise(values) > floor:
            values = make_smoothing_spline(traj.t_s, values, lam=lam)(traj.t_s)
        columns[name] = values
    return Trajectory(traj.t_s, columns["x"], columns["y"], columns["z"], columns["yaw"], traj.speed)


@dataclass(frozen=True)
class Reference(Trajectory):
    """The input (after its lead-in) sampled every ``dt_s``, with what the controllers derive from it.

    The :class:`Trajectory` fields are the reference point's timed path; all arrays have one length.
    """

    dt_s: float
    accel: np.ndarray
    """Along-track acceleration (m/s^2), the speed loop's feed-forward."""
    yaw_rate: np.ndarray
    grade: np.ndarray
    """Sine of the road's slope along the path (> 0 climbing)."""
    front_x: np.ndarray
    front_y: np.ndarray
    front_heading: np.ndarray
    """Direction the front-axle centre moves (rad); held through standstills."""
    front_s: np.ndarray
    """Arc length along the front-axle path (m)."""
    n_input: int
    """Samples up to the input's end; later ones are the straight pad."""
    governor_share: np.ndarray | None = None
    """Per sample, the grip governor's threshold over the usable grip (the optimiser's), or None: 1."""

    def index_after(self, dt_s: float) -> np.ndarray:
        """Per sample, the index ``dt_s`` later (clamped to the last sample)."""
        return np.minimum(np.arange(len(self)) + int(round(dt_s / self.dt_s)), len(self) - 1)

    def front_point_at(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points of the front-axle path at arc lengths ``s_m``, continued straight past its end."""
        x = np.interp(s_m, self.front_s, self.front_x)
        y = np.interp(s_m, self.front_s, self.front_y)
        beyond = np.maximum(s_m - self.front_s[-1], 0.0)
        return x + beyond * math.cos(self.front_heading[-1]), y + beyond * math.sin(self.front_heading[-1])


def _hold_undefined(angle: np.ndarray, defined: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Angles where ``defined``, else the last defined one (the first one before any)."""
    if not defined.any():
        return fallback
    idx = np.where(defined, np.arange(len(angle)), -1)
    np.maximum.accumulate(idx, out=idx)
    idx[idx < 0] = int(np.argmax(defined))
    return np.unwrap(angle[idx])


def pad_end(traj: Trajectory, pad_s: float = END_PAD_S) -> Trajectory:
    """The trajectory continued straight at its final heading and speed for ``pad_s``."""
    dt = np.arange(1, 11) * pad_s / 10
    v, psi = traj.speed[-1], traj.yaw[-1]
    return Trajectory(
        np.concatenate([traj.t_s, traj.t_s[-1] + dt]),
        np.concatenate([traj.x, traj.x[-1] + v * dt * math.cos(psi)]),
        np.concatenate([traj.y, traj.y[-1] + v * dt * math.sin(psi)]),
        np.concatenate([traj.z, np.full(10, traj.z[-1])]),
        np.concatenate([traj.yaw, np.full(10, psi)]),
        np.concatenate([traj.speed, np.full(10, v)]),
    )


def build_reference(traj: Trajectory, wheelbase_m: float, dt_s: float) -> Reference:
    """Resample ``traj`` every ``dt_s`` with shape-preserving cubics (no overshoot at stops)."""
    n_input = int(math.floor((traj.t_s[-1] - traj.t_s[0]) / dt_s + 1e-9)) + 1
    padded = pad_end(traj)
    n = int(math.floor((padded.t_s[-1] - padded.t_s[0]) / dt_s + 1e-9)) + 1
    t = padded.t_s[0] + dt_s * np.arange(n)
    fx, fy, fyaw = (PchipInterpolator(padded.t_s, a) for a in (padded.x, padded.y, padded.yaw))
    x, y, yaw = fx(t), fy(t), fyaw(t)
    dx, dy, yaw_rate = fx(t, 1), fy(t, 1), fyaw(t, 1)
    speed = np.maximum(np.interp(t, padded.t_s, padded.speed), 0.0)
    accel = np.gradient(speed, t)
    z = np.interp(t, padded.t_s, padded.z)
    dz = np.gradient(z, t)
    ground_speed = np.hypot(dx, dy)
    grade = np.where(ground_speed > MOVING_M_S, dz / np.maximum(np.hypot(ground_speed, dz), 1e-9), 0.0)
    front_x = x + wheelbase_m * np.cos(yaw)
    front_y = y + wheelbase_m * np.sin(yaw)
    fdx = dx - wheelbase_m * yaw_rate * np.sin(yaw)
    fdy = dy + wheelbase_m * yaw_rate * np.cos(yaw)
    front_speed = np.hypot(fdx, fdy)
    front_heading = _hold_undefined(np.arctan2(fdy, fdx), front_speed > MOVING_M_S, yaw)
    front_s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(front_x), np.diff(front_y)))])
    return Reference(
        t_s=t, x=x, y=y, z=z, yaw=yaw, speed=speed, dt_s=dt_s, accel=accel, yaw_rate=yaw_rate, grade=grade,
        front_x=front_x, front_y=front_y, front_heading=front_heading, front_s=front_s, n_input=n_input,
    )  # fmt: skip
