"""Time sync: the offset between the GPS and video clocks from the speed profiles.

When the scene gives neither ``video_start_utc`` nor ``time_offset_s``, ingest put the first fix
at video time 0. The true offset d (video time of a fix = its logged time + d) is found by
least squares on a grid: GPS Doppler speed v_g(t_i) against the metric SfM speed v_s(t_i + d),
with a free gain k absorbing any remaining scale error,

    J(d) = min_k sum_i (v_g,i - k v_s(t_i + d))^2 / N(d),

refined by a parabola through the minimum. Its standard error follows from the curvature of
the summed cost, sigma_d^2 = 2 s^2 / J''_sum with s^2 = J_min_sum / (N - 2) (Gauss-Newton).
Speed changes make the offset observable; at constant speed sigma_d is large, and says so.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.fuse.inputs import Gps


@dataclass(frozen=True)
class TimeSync:
    offset_s: float
    """Added to the GPS times of ingest/gps.csv to put them on video time."""
    sigma_s: float | None
    method: str
    """'given' (scene fixed the clock), 'speed_profile' (estimated) or 'not_estimable'."""


def metric_speed(t_key_s: np.ndarray, centres_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed (m/s) between consecutive keyframes, at the step midpoints."""
    return 0.5 * (t_key_s[1:] + t_key_s[:-1]), np.linalg.norm(np.diff(centres_m, axis=0), axis=1) / np.diff(t_key_s)


def profile_cost(gps: Gps, t_mid_s: np.ndarray, speed_m_s: np.ndarray, offsets_s: np.ndarray, min_overlap: int):
    """Summed squared residual and fix count for each candidate offset (vectorised over the grid)."""
    t = gps.t_s[None, :] + offsets_s[:, None]
    inside = (t >= t_mid_s[0]) & (t <= t_mid_s[-1]) & np.isfinite(gps.speed_m_s)[None, :]
    v_s = np.interp(t, t_mid_s, speed_m_s) * inside
    v_g = np.where(inside, np.nan_to_num(gps.speed_m_s)[None, :], 0.0)
    gain = np.sum(v_g * v_s, axis=1) / np.maximum(np.sum(v_s**2, axis=1), 1e-12)
    cost = np.sum((v_g - gain[:, None] * v_s) ** 2 * inside, axis=1)
    count = inside.sum(axis=1)
    cost[count < min_overlap] = np.inf
    return cost, count


def estimate_offset(
    gps: Gps, t_key_s: np.ndarray, centres_m: np.ndarray, max_offset_s: float, step_s: float
) -> TimeSync:
    """The offset minimising the speed mismatch within +-``max_offset_s`` (see module docstring)."""
    t_mid, speed = metric_speed(t_key_s, centres_m)
    offsets = np.arange(-max_offset_s, max_offset_s + step_s / 2, step_s)
    min_overlap = max(5, int(0.5 * np.isfinite(gps.speed_m_s).sum()))
    cost, count = profile_cost(gps, t_mid, speed, offsets, min_overlap)
    if not np.isfinite(cost).any():
        return TimeSync(0.0, None, "not_estimable")
    mean = np.where(count > 0, cost / np.maximum(count, 1), np.inf)
    best = int(np.argmin(mean))
    half = max(2, int(round(0.2 / step_s)))
    window = slice(max(0, best - half), min(len(offsets), best + half + 1))
    ok = np.isfinite(cost[window])
    a, b, _ = np.polyfit(offsets[window][ok] - offsets[best], cost[window][ok], 2)
    if a <= 0:
        return TimeSync(float(offsets[best]), None, "speed_profile")
    offset = float(offsets[best] - b / (2 * a))
    n = int(count[best])
    s2 = cost[best] / max(n - 2, 1)
    return TimeSync(offset, float(np.sqrt(2 * s2 / (2 * a))), "speed_profile")
