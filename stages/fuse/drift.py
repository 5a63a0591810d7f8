"""Heading drift of an SfM model, measured against the GPS Doppler course and removed.

Monocular SfM accumulates rotation error step by step; over a clip it shows as a heading that
turns away from the true one at a slow rate. The graph trusts SfM's relative rotation tightly
(0.1 deg per keyframe step), so a slow drift is not undone by the course factors there (yaw RMS
1.2 deg with a 0.5 deg/s drift injected into synthetic SfM on curvy_road). The first-order model
of the drift, yaw_sfm(t) - course(t) = a + w t, is fitted robustly (Huber IRLS) and, where w is
significant, the model's relative motion is re-integrated with -w dt of yaw per step about the
vehicle's up axis (the step's translation turns with it: SfM measures the direction of motion
relative to the camera, so drift turns the heading and the path together).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages import geometry, robust
from stages.fuse.inputs import Gps

SIGNIFICANCE_SIGMA = 3.0
"""A drift rate is removed only beyond this many standard errors (a sound model is left as it is)."""


@dataclass(frozen=True)
class HeadingDrift:
    rate_rad_s: float
    sigma_rad_s: float
    fixes: int
    course_sigma_rad: float
    """Robust (MAD) scatter of the course about the drift line: the course noise, with SfM's
    heading noise in it, free of the road's curvature."""

    @property
    def significant(self) -> bool:
        return abs(self.rate_rad_s) > SIGNIFICANCE_SIGMA * self.sigma_rad_s


def heading_drift(t_key_s, world_from_vehicle, gps: Gps, antenna_m: np.ndarray, driving_m_s: float, huber_k: float):
    """Robust line fit of the SfM heading minus the vehicle heading from the course over the
    moving fixes in the model's span; None with fewer than five such fixes. The course is the
    antenna's, which leads the heading in a turn by beta = atan2(w r_x, v - w r_y) (w: SfM yaw rate)."""
    yaw = np.unwrap(geometry.yaw_pitch_roll(world_from_vehicle[:, :3, :3])[:, 0])
    inside = (gps.t_s >= t_key_s[0]) & (gps.t_s <= t_key_s[-1])
    use = inside & np.isfinite(gps.course_yaw_rad) & (np.nan_to_num(gps.speed_m_s) > driving_m_s)
    if use.sum() < 5:
        return None
    t_s = gps.t_s[use]
    rate = np.interp(t_s, t_key_s, np.gradient(yaw, t_key_s))
    beta = np.arctan2(rate * antenna_m[0], gps.speed_m_s[use] - rate * antenna_m[1])
    diff = np.unwrap(np.angle(np.exp(1j * (np.interp(t_s, t_key_s, yaw) - gps.course_yaw_rad[use] + beta))))
    t = t_s - t_s.mean()
    design = np.column_stack([np.ones_like(t), t])
    weights = np.ones_like(t)
    for _ in range(5):  # Huber IRLS
        coef = np.linalg.lstsq(design * weights[:, None], diff * weights, rcond=None)[0]
        res = diff - design @ coef
        scale = robust.mad_sigma(res) + 1e-9
        weights = np.sqrt(robust.huber_weights(res / scale, huber_k))
    sigma = scale / np.sqrt(np.sum(weights**2 * t**2))
    return HeadingDrift(float(coef[1]), float(sigma), int(use.sum()), float(scale))


def remove_drift(t_key_s: np.ndarray, world_from_vehicle: np.ndarray, rate_rad_s: float) -> np.ndarray:
    """T'_k = T'_{k-1} Rz(-w dt_k) (T_{k-1}^-1 T_k), from T'_0 = T_0."""
    rel = geometry.relative_steps(world_from_vehicle)
    kick = geometry.pose(geometry.rotation_z(-rate_rad_s * np.diff(t_key_s)), np.zeros((len(rel), 3)))
    return geometry.chain(world_from_vehicle[0], kick @ rel)
