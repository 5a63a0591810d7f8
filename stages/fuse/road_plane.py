"""Local metric scale of monocular SfM from the camera height over the road plane.

Monocular SfM knows shape, not size, and its scale drifts along the clip. The road under the
camera gives the size locally: the optical centre is a known height above the road (camera
mount), so a plane fitted to reconstructed points below the camera gives metres per model unit
at every keyframe. GPS then fixes position, heading and any remaining average scale error (sim3.py).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from stages import geometry, robust
from stages.fuse.inputs import Rig, SfmModel


@dataclass(frozen=True)
class RoadView:
    """Which points count as road: a cone ahead of and below the camera, in vehicle axes."""

    min_depression_deg: float
    max_depression_deg: float
    max_lateral_ratio: float
    min_points: int
    max_tilt_deg: float


@dataclass(frozen=True)
class LocalScale:
    """Metres per model unit at each keyframe (smoothed), with its relative standard error."""

    scale: np.ndarray
    rel_sigma: np.ndarray
    measured: np.ndarray
    """Keyframes with a usable road plane."""

    @property
    def drift(self) -> float:
        """How far the smoothed scale wandered over the model (``relative_spread``)."""
        return relative_spread(self.scale)


def relative_spread(scale: np.ndarray) -> float:
    """(max - min) / median of a scale along a model: how far monocular scale wandered."""
    return float(np.ptp(scale) / np.median(scale))


def robust_plane(points: np.ndarray, iterations: int = 3) -> tuple[np.ndarray, float, int]:
    """Plane n.p + d = 0 by total least squares (normal: least eigenvector of the scatter matrix),
    re-fitted on points within 3 sigma (MAD) of the previous fit."""
    keep = np.ones(len(points), bool)
    for _ in range(iterations):
        centroid = points[keep].mean(axis=0)
        centred = points[keep] - centroid
        normal = np.linalg.eigh(centred.T @ centred)[1][:, 0]
        dist = (points - centroid) @ normal
        spread = robust.mad_sigma(dist[keep]) + 1e-12
        keep = np.abs(dist) < 3 * spread
    return normal, float(-normal @ centroid), int(keep.sum())


def road_height(points_cam: np.ndarray, vehicle_from_cam_rot: np.ndarray, view: RoadView) -> float:
    """Distance (model units) from the optical centre to the road plane under it, NaN if unsure.

    ``points_cam`` are model points in this camera's frame. Scale-free selection: direction from
    the camera between the depression limits below the vehicle's horizon, within a lateral cone.
    """
    p_v = points_cam @ vehicle_from_cam_rot.T  # the points in vehicle axes (rotation only)
    ahead = p_v[:, 0] > 0
    depression = np.degrees(np.arctan2(-p_v[:, 2], p_v[:, 0]))
    road = ahead & (depression > view.min_depression_deg) & (depression < view.max_depression_deg)
    road &= np.abs(p_v[:, 1]) < view.max_lateral_ratio * p_v[:, 0]
    if road.sum() < view.min_points:
        return np.nan
    normal, d, inliers = robust_plane(p_v[road])
    tilt_deg = np.degrees(np.arccos(min(1.0, abs(normal[2]))))
    if inliers < view.min_points or tilt_deg > view.max_tilt_deg:
        return np.nan
    return abs(d)


def local_scale(model: SfmModel, rig: Rig, view: RoadView, window_s: float, fallback_rel_sigma: float) -> LocalScale | None:
    """Per-keyframe metres per unit = camera height / road height, median-smoothed over ``window_s``.

    Its relative standard error is the MAD scatter of log-scale about the smoothed curve divided
    by the square root of the keyframes in a window. None when too few keyframes see the road.
    """
    cam_from_world = geometry.invert(model.world_from_cam)
    heights = np.array([
        road_height(geometry.transform_points(cam_from_world[k][None], model.points.xyz), rig.vehicle_from_cam[:3, :3], view)
        for k in range(len(model.t_s))
    ])
    measured = np.isfinite(heights)
    if measured.sum() < max(3, 0.3 * len(heights)):
        return None
    log_s = np.log(rig.camera_height_m / heights)
    log_s = np.interp(model.t_s, model.t_s[measured], log_s[measured])
    per_window = max(1, int(round(window_s / np.median(np.diff(model.t_s)))))
    smooth = median_filter(log_s, size=per_window | 1, mode="nearest")
    scatter = robust.mad_sigma((log_s - smooth)[measured])
    rel_sigma = np.full(len(heights), max(scatter / np.sqrt(per_window), 1e-3))
    rel_sigma[~measured] = fallback_rel_sigma
    return LocalScale(np.exp(smooth), rel_sigma, measured)
