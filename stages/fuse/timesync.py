"""Time sync: the offset between the GPS and video clocks from the speed and course profiles.

When the scene gives neither ``video_start_utc`` nor ``time_offset_s``, ingest put the first fix
at video time 0. The true offset d (video time of a fix = its logged time + d) is found on a
grid, matching two profiles of the metric SfM model against the fixes:

- speed: GPS Doppler speed v_g(t_i) against the SfM speed v_s(t_i + d), residual
  v_g,i - k v_s(t_i + d) with a free gain k (the median ratio) for the remaining scale error;
- course: the GPS course c_i against the direction of travel psi(t_i + d) of the antenna on the
  SfM path (the heading integrated from the relative rotations plus each step's direction off
  it, so a slide counts as what the course sees), residual c_i - psi - a with a free heading
  offset a (the median).

Speed changes and turns make the offset observable. Speed alone was not enough with real SfM on
curvy_road, whose scale drifts by +-5% while the car holds 20-23 m/s: a 1.5 s shift came back
1.38 s on one scenery seed, and on another at the far end of the +-5 s search with the wrong
sign (+4.89 s). Its bends carry the timing instead. Each profile is scored per fix by a Tukey biweight of its residuals in units of their
robust sigma (robust_chi2), the two scores are summed, the minimum is refined by a parabola,
and the standard error follows from the curvature of the summed chi-square, sigma_d^2 =
2 / chi2''. At constant speed on a straight road sigma_d is large, and says so.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages import geometry, robust
from stages.fuse.inputs import Gps

MIN_FIXES = 5
"""Fewest fixes a profile must overlap to take part."""


@dataclass(frozen=True)
class TimeSync:
    offset_s: float
    """Added to the GPS times of ingest/gps.csv to put them on video time."""
    sigma_s: float | None
    method: str
    """'given' (scene fixed the clock), 'profile_match' (estimated from the speed and course profiles) or 'not_estimable'."""


@dataclass(frozen=True)
class Profiles:
    """What the SfM model says at its keyframe-step midpoints, for the GPS antenna."""

    t_mid_s: np.ndarray
    speed_m_s: np.ndarray
    travel_rad: np.ndarray
    """Direction of the antenna's travel, unwrapped, from an arbitrary zero (the model has no north)."""


def profiles(t_key_s: np.ndarray, world_from_vehicle: np.ndarray, antenna_m: np.ndarray) -> Profiles:
    """Speed and direction of travel of the antenna per keyframe step of metric vehicle poses.
    The heading is the sum of the steps' yaw about the vehicle's own up axis (no gravity needed);
    the antenna's own track matters in a bend, where it leads the heading by about w r_x / v
    (worked out for curvy_road: 0.1 rad/s x 1.3 m / 20 m/s = 0.4 deg, 0.07 s at that turn rate)."""
    world_from_antenna = world_from_vehicle @ geometry.pose(np.eye(3), antenna_m)
    rel = geometry.relative_steps(world_from_antenna)
    heading = np.concatenate([[0.0], np.cumsum(geometry.yaw_pitch_roll(rel[:, :3, :3])[:, 0])])[:-1]
    travel = np.unwrap(heading + np.arctan2(rel[:, 1, 3], rel[:, 0, 3]))
    return Profiles(0.5 * (t_key_s[1:] + t_key_s[:-1]), np.linalg.norm(rel[:, :3, 3], axis=1) / np.diff(t_key_s), travel)


def at_offsets(gps: Gps, t_mid_s: np.ndarray, values: np.ndarray, offsets_s: np.ndarray, measured: np.ndarray):
    """(model value at each fix for each offset, mask of fixes inside the model and measured)."""
    t = gps.t_s[None, :] + offsets_s[:, None]
    inside = (t >= t_mid_s[0]) & (t <= t_mid_s[-1]) & measured[None, :]
    return np.interp(t, t_mid_s, values), inside


def speed_residuals(gps: Gps, p: Profiles, offsets_s: np.ndarray, moving_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, fixes) speed residuals after a free gain per offset (the median speed ratio, so a
    fix at an impact does not set it), and where they exist."""
    v_s, inside = at_offsets(gps, p.t_mid_s, p.speed_m_s, offsets_s, np.isfinite(gps.speed_m_s))
    v_g = np.nan_to_num(gps.speed_m_s)[None, :]
    ratio = np.where(inside & (v_s > moving_m_s), v_g / np.maximum(v_s, 1e-9), np.nan)
    gain = np.nan_to_num(np.nanmedian(np.where(np.isnan(ratio).all(axis=1)[:, None], 1.0, ratio), axis=1), nan=1.0)
    return np.where(inside, v_g - gain[:, None] * v_s, 0.0), inside


def course_residuals(gps: Gps, p: Profiles, offsets_s: np.ndarray, moving_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(offsets, fixes) course residuals after a free heading offset per offset (their median about
    the circular mean, so a fix at an impact does not set it), and where they exist."""
    measured = np.isfinite(gps.course_yaw_rad) & (np.nan_to_num(gps.speed_m_s) > moving_m_s)
    psi, inside = at_offsets(gps, p.t_mid_s, p.travel_rad, offsets_s, measured)
    res = np.where(inside, np.nan_to_num(gps.course_yaw_rad)[None, :] - psi, 0.0)
    res = np.angle(np.exp(1j * (res - np.angle(np.sum(np.exp(1j * res) * inside, axis=1))[:, None])))
    median = np.nan_to_num(np.nanmedian(np.where(inside, res, np.nan), axis=1))
    return np.where(inside, res - median[:, None], 0.0), inside


def robust_chi2(res: np.ndarray, inside: np.ndarray, min_overlap: int) -> np.ndarray:
    """Per offset, the Tukey-biweight chi-square of the residuals in units of their robust sigma,
    per fix (inf where fewer than ``min_overlap`` fixes overlap). The sigma is the smallest MAD over
    the offsets (least median of squares), common to all so that the costs compare; the
    biweight caps a fix that straddles an impact, where keyframes smear a jump of speed or
    course that a fix sees sharply (intersection: one fix 16 ms before impact, 16 deg off,
    pulled a squared-error fit 0.8 s away)."""
    count = inside.sum(axis=1)
    enough = count >= min_overlap
    if not enough.any():
        return np.full(len(res), np.inf)
    sigma = robust.mad_sigma(np.where(inside[enough], res[enough], np.nan), axis=1)
    u = res / max(float(sigma.min()), 1e-12)
    return np.where(enough, np.sum(robust.tukey_cost(u) * inside, axis=1) / np.maximum(count, 1), np.inf)


def estimate_offset(
    gps: Gps, t_key_s: np.ndarray, world_from_vehicle: np.ndarray, antenna_m: np.ndarray,
    max_offset_s: float, step_s: float, moving_m_s: float,
) -> TimeSync:  # fmt: skip
    """The offset best matching both profiles within +-``max_offset_s`` (see module docstring)."""
    p = profiles(t_key_s, world_from_vehicle, antenna_m)
    offsets = np.arange(-max_offset_s, max_offset_s + step_s / 2, step_s)
    per_fix, fixes = np.zeros(len(offsets)), np.zeros(len(offsets))
    for res, inside in (speed_residuals(gps, p, offsets, moving_m_s), course_residuals(gps, p, offsets, moving_m_s)):
        count = inside.sum(axis=1)
        if count.max() >= MIN_FIXES:
            per_fix += robust_chi2(res, inside, max(MIN_FIXES, int(0.5 * count.max())))
            fixes = np.maximum(fixes, count)
    if not np.isfinite(per_fix).any() or not per_fix.any():
        return TimeSync(0.0, None, "not_estimable")
    best = int(np.argmin(per_fix))
    half = max(2, int(round(0.2 / step_s)))
    window = slice(max(0, best - half), min(len(offsets), best + half + 1))
    ok = np.isfinite(per_fix[window])
    a, b, _ = np.polyfit(offsets[window][ok] - offsets[best], per_fix[window][ok] * fixes[best], 2)
    if a <= 0:
        return TimeSync(float(offsets[best]), None, "profile_match")
    return TimeSync(float(offsets[best] - b / (2 * a)), float(np.sqrt(1 / a)), "profile_match")
