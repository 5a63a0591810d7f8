"""Apparent slip of an SfM model: the sideways part of each keyframe step at the rear axle, where
a rolling tyre allows none, and its noise removed.

The reference point of a car that is not sliding moves along its heading (the non-holonomic
constraint of the kinematic vehicle the simulator drives). Over one keyframe step on an arc the
chord leaves at half the step's yaw change, so the apparent slip of step k is

    slip_k = atan2(t_y, t_x) - dyaw_k / 2,   (t, dyaw) of the relative motion T_k^-1 T_k+1.

Real monocular SfM measures rotation far better than the direction of a short forward step:
the steps' apparent slip scatters by 0.09-0.33 deg about its median (robust sigma, five clips),
with runs of three or four steps at 1.1-1.9 deg where keyframes thin out on curvy_road, against
a true slip of zero; those alone put 0.5 m of sideways error into one second of the fused path
(70% of its RPE). A slide is different: after an impact the car moves tens of degrees off its
heading (intersection: 53 deg, 385 sigma) or a few (curvy_road after contact: 2.7 deg, 6-12
sigma), and that motion must survive. So the noise is measured per model and a step whose slip
lies within ``SLIDE_SIGMA`` of its median is put back on its heading; a step beyond is a slide
and keeps SfM's motion. The median stays: a constant offset is a camera yaw that the mount
calibration missed, and it turns heading and path together.

Not done in the factor graph: a robust non-holonomic factor there (Huber) let the sideways
motion of a model bent at 1.5 deg/s be absorbed, so the disagreement gate no longer saw it.
Here a bent model's slip grows along the clip and its scatter with it (4.8-7.1 deg against
0.09-0.33), and fuse does not use such a model at all (FuseConfig.max_slip_scatter_deg).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages import geometry, robust
from stages.geometry import wrap_angle

SLIDE_SIGMA = 6.0
"""A step's apparent slip beyond this many robust sigmas from the model's median is a slide.
Measured on curvy_road with seeds 33, 11 and 23: the noise runs peak at 5.0, 3.4 and 6.6 sigma,
the post-contact slides lie at 7.5-9.3, 6.1-8.9 and 7.5-12.5 sigma. Fused RPE (m) by threshold:
4: 0.108/0.087/0.172, 6: 0.095/0.087/0.121, 8: 0.104/0.106/0.100; 6 keeps every slide step."""
MIN_STEPS = 10
"""Fewest moving steps to measure a model's slip noise; shorter models are left as they are."""


@dataclass(frozen=True)
class Slip:
    angle_rad: np.ndarray
    """(k-1,) apparent slip per keyframe step (NaN where the car barely moved)."""
    median_rad: float
    sigma_rad: float
    """Robust scatter (MAD) of the slip about its median: the model's noise."""

    @property
    def slide(self) -> np.ndarray:
        """Steps whose slip is a slide rather than noise."""
        return np.abs(wrap_angle(self.angle_rad - self.median_rad)) > SLIDE_SIGMA * self.sigma_rad


def half_yaw(relative: np.ndarray) -> np.ndarray:
    return 0.5 * geometry.yaw_pitch_roll(relative[:, :3, :3])[:, 0]


def apparent_slip(t_key_s: np.ndarray, world_from_vehicle: np.ndarray, min_speed_m_s: float) -> Slip | None:
    """Slip of each keyframe step of metric poses; None with fewer than MIN_STEPS moving steps."""
    rel = geometry.relative_steps(world_from_vehicle)
    moving = np.linalg.norm(rel[:, :2, 3], axis=1) > min_speed_m_s * np.diff(t_key_s)
    if moving.sum() < MIN_STEPS:
        return None
    angle = np.where(moving, wrap_angle(np.arctan2(rel[:, 1, 3], rel[:, 0, 3]) - half_yaw(rel)), np.nan)
    median = float(np.nanmedian(angle))
    sigma = float(robust.mad_sigma(wrap_angle(angle - median)))  # NaN steps (unmoving) left out
    return Slip(angle, median, max(sigma, 1e-6))


def without_slip_noise(world_from_vehicle: np.ndarray, slip: Slip) -> np.ndarray:
    """The poses re-integrated with each noise-level step turned onto its heading (plus the median
    slip), its forward and vertical motion and its rotation unchanged; slides and unmoving steps as SfM has them."""
    rel = geometry.relative_steps(world_from_vehicle)
    noise = np.isfinite(slip.angle_rad) & ~slip.slide
    rel[noise, 1, 3] = rel[noise, 0, 3] * np.tan(half_yaw(rel[noise]) + slip.median_rad)
    return geometry.chain(world_from_vehicle[0], rel)
