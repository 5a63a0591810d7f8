"""Metric scale for monocular SfM: local scale from the camera height over the road plane, then
a robust gravity-aware similarity (Sim3 with yaw only, after levelling) onto the GPS antenna fixes.

Monocular SfM knows shape, not size, and its scale drifts along the clip. The road under the
camera gives the size locally: the optical centre is a known height above the road (camera
mount), so a plane fitted to reconstructed points below the camera gives metres per model unit
at every keyframe. GPS then fixes position, heading and any remaining average scale error.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from stages import geometry
from stages.errors import InputError
from stages.fuse.inputs import Gps, Rig, SfmModel

MAD_TO_SIGMA = 1.4826  # sigma of a normal distribution per median absolute deviation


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
        spread = MAD_TO_SIGMA * np.median(np.abs(dist[keep])) + 1e-12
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
        road_height(geometry.transform_points(cam_from_world[k][None], model.points), rig.vehicle_from_cam[:3, :3], view)
        for k in range(len(model.t_s))
    ])
    measured = np.isfinite(heights)
    if measured.sum() < max(3, 0.3 * len(heights)):
        return None
    log_s = np.log(rig.camera_height_m / heights)
    log_s = np.interp(model.t_s, model.t_s[measured], log_s[measured])
    per_window = max(1, int(round(window_s / np.median(np.diff(model.t_s)))))
    smooth = median_filter(log_s, size=per_window | 1, mode="nearest")
    scatter = MAD_TO_SIGMA * np.median(np.abs((log_s - smooth)[measured]))
    rel_sigma = np.full(len(heights), max(scatter / np.sqrt(per_window), 1e-3))
    rel_sigma[~measured] = fallback_rel_sigma
    return LocalScale(np.exp(smooth), rel_sigma, measured)


def rough_scale(model: SfmModel, gps: Gps) -> float:
    """Metres per unit from median moving speeds (Doppler), or net displacements: offset-insensitive."""
    centres = model.world_from_cam[:, :3, 3]
    speed_units = np.linalg.norm(np.diff(centres, axis=0), axis=1) / np.diff(model.t_s)
    moving = np.isfinite(gps.speed_m_s) & (gps.speed_m_s > 1.0)
    if moving.sum() >= 3 and np.median(speed_units) > 0:
        return float(np.median(gps.speed_m_s[moving]) / np.median(speed_units[speed_units > 0.2 * np.median(speed_units)]))
    return float(np.linalg.norm(gps.enu_m[-1] - gps.enu_m[0]) / max(np.linalg.norm(centres[-1] - centres[0]), 1e-9))


def rescale(model: SfmModel, step_scale: np.ndarray) -> np.ndarray:
    """World-from-camera poses with each keyframe step's translation multiplied by its scale.

    c'_0 = s_0 c_0, c'_k+1 = c'_k + s_(k+1/2) (c_k+1 - c_k): the local scale is applied to the
    motion, so drift is undone along the track (a single global scale cannot do that).
    """
    centres = model.world_from_cam[:, :3, 3]
    mid = 0.5 * (step_scale[1:] + step_scale[:-1])
    steps = np.diff(centres, axis=0) * mid[:, None]
    out = model.world_from_cam.copy()
    out[:, :3, 3] = step_scale[0] * centres[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return out


@dataclass(frozen=True)
class Alignment:
    """ENU poses of a model's keyframes after levelling and the robust 4-DoF similarity to GPS."""

    world_from_cam: np.ndarray
    t_key_s: np.ndarray
    scale: float
    """Similarity scale applied on top of the input poses (1 if they were already metric)."""
    gps_used: np.ndarray
    """Indices of the GPS fixes inside the model's time span."""
    inlier: np.ndarray
    residual_m: np.ndarray
    """Horizontal antenna residual at each used fix."""


def antenna_positions(world_from_cam: np.ndarray, t_key_s: np.ndarray, t_s: np.ndarray, rig: Rig) -> np.ndarray:
    """Antenna positions at ``t_s`` from keyframe camera poses (exact SE(3) interpolation)."""
    world_from_vehicle = geometry.interpolate_poses(t_key_s, world_from_cam, t_s) @ geometry.invert(rig.vehicle_from_cam)
    return geometry.transform_points(world_from_vehicle, rig.antenna_m)


def huber_weights(r_normalised: np.ndarray, k: float) -> np.ndarray:
    """IRLS weights of the Huber loss: 1 inside k, k/|r| outside."""
    a = np.abs(r_normalised)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-12))


def apply_similarity(world_from_cam: np.ndarray, s: float, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = world_from_cam.copy()
    out[:, :3, :3] = rot @ world_from_cam[:, :3, :3]
    out[:, :3, 3] = s * world_from_cam[:, :3, 3] @ rot.T + t
    return out


def align_to_gps(
    world_from_cam: np.ndarray, t_key_s: np.ndarray, gps: Gps, sigma_h_m: np.ndarray, rig: Rig, huber_k: float, gate: float,
    with_scale: bool = True,
) -> Alignment:
    """Level the model (mean vehicle up -> +z), then fit yaw, scale and translation to the fixes by
    Huber IRLS (sigma from HDOP); fixes beyond ``gate`` sigma end as outliers and get zero weight.

    The antenna lever arm is rotated with each pose, and re-applied after the scale is known.
    ``with_scale`` False keeps the input's scale (already fixed by Doppler speed).
    """
    used = np.flatnonzero((gps.t_s >= t_key_s[0]) & (gps.t_s <= t_key_s[-1]))
    if len(used) < 3:
        raise ValueError("fewer than three GPS fixes overlap the model")
    up = (world_from_cam[:, :3, :3] @ rig.vehicle_from_cam[:3, :3].T)[:, :, 2].mean(axis=0)
    poses = apply_similarity(world_from_cam, 1.0, geometry.level_rotation(up), np.zeros(3))
    dst, sigma = gps.enu_m[used], sigma_h_m[used]
    weights, total_scale = 1.0 / sigma**2, 1.0
    for _ in range(12):
        src = antenna_positions(poses, t_key_s, gps.t_s[used], rig)
        s, rot, t = geometry.similarity_4dof(src, dst, weights, with_scale)
        poses, total_scale = apply_similarity(poses, s, rot, t), total_scale * s
        r = np.linalg.norm((antenna_positions(poses, t_key_s, gps.t_s[used], rig) - dst)[:, :2], axis=1) / sigma
        inlier = r < gate
        weights = huber_weights(r, huber_k) * inlier / sigma**2
    return Alignment(poses, t_key_s, total_scale, used, inlier, r * sigma)


def check_direction(alignment: Alignment, gps: Gps, sigma_h_m: np.ndarray, rig: Rig, path) -> None:
    """Error if the aligned vehicle faces against the direction GPS says it travels (a reversed
    or mirrored reconstruction), rather than exporting a path driven backwards."""
    world_from_vehicle = alignment.world_from_cam @ geometry.invert(rig.vehicle_from_cam)
    step = max(1, int(np.ceil(1.0 / gps.period_s)))
    idx = alignment.gps_used[alignment.inlier]
    if len(idx) < 2 * step + 1:
        return
    travel = gps.enu_m[idx[2 * step :], :2] - gps.enu_m[idx[: -2 * step], :2]
    t_mid = gps.t_s[idx[step:-step]]
    # a displacement well above the noise of a difference of two fixes (sqrt(2) sigma per axis)
    moving = np.linalg.norm(travel, axis=1) > 4.0 * np.median(sigma_h_m)
    if moving.sum() < 3:
        return
    key = np.clip(np.searchsorted(alignment.t_key_s, t_mid[moving]), 0, len(alignment.t_key_s) - 1)
    forward = world_from_vehicle[key, :2, 0]
    agree = np.sum(forward * travel[moving], axis=1) > 0
    if agree.mean() < 0.5:
        raise InputError(
            path,
            f"SfM disagrees with GPS on the direction of travel: the reconstructed camera faces against "
            f"the GPS track at {100 * (1 - agree.mean()):.0f}% of moving fixes (reversed or mirrored model)",
        )



def speed_ratio(world_from_cam: np.ndarray, t_key_s: np.ndarray, gps: Gps, driving_m_s: float):
    """Fix times and metric-SfM / GPS-Doppler speed ratios at the fixes where the car drives."""
    t_mid = 0.5 * (t_key_s[1:] + t_key_s[:-1])
    speed = np.linalg.norm(np.diff(world_from_cam[:, :3, 3], axis=0), axis=1) / np.diff(t_key_s)
    use = (gps.t_s >= t_mid[0]) & (gps.t_s <= t_mid[-1]) & (np.nan_to_num(gps.speed_m_s) > driving_m_s)
    return gps.t_s[use], np.interp(gps.t_s[use], t_mid, speed) / gps.speed_m_s[use]


def along_track_m(world_from_cam: np.ndarray) -> np.ndarray:
    """Distance travelled by the camera centre up to each keyframe (model units)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(world_from_cam[:, :3, 3], axis=0), axis=1))])


KINK_NOISE_RATIO = 2.0
"""A kink of the speed profile at a fix matters when the chord error it makes, d2 T / 8 for a
second difference d2 over the window T, exceeds this many times the fix's speed noise x T."""


def steady_speed(gps: Gps, window_s: tuple[np.ndarray, np.ndarray], speed_noise_m_s: float) -> np.ndarray:
    """Fixes whose window (start, end per fix) holds no kink of the Doppler speed profile.

    A kink (an impact, a stop) shows as a second difference d2 of speed at the fixes around
    it; with the speed piecewise linear, the SfM chord over the window then differs from speed x
    T by d2 T / 8, so a fix is flagged where |d2| / 8 exceeds KINK_NOISE_RATIO x its speed
    noise (at 2, also 6.5 sigma of d2's own noise). A lone flagged fix, or a run of three or
    more, is dropped. Two flagged fixes in a row bracket one kink, placed where the speed lines
    through the fixes on either side meet (curvy_road: 14.38 s, the contact at 14.385 s); only a
    fix whose window holds it is dropped (intersection's fix 16 ms before its impact had raised
    the speed before it by 3%: fused RPE 0.137 -> 0.081 m, speed RMS 0.163 -> 0.123 m/s)."""
    v, t = np.nan_to_num(gps.speed_m_s), gps.t_s
    flagged = np.zeros(len(gps), bool)  # the first and last fix cannot be tested; kept
    flagged[1:-1] = np.abs(v[2:] - 2 * v[1:-1] + v[:-2]) / 8 > KINK_NOISE_RATIO * max(speed_noise_m_s, 0.02)
    steady = ~flagged
    padded = np.concatenate([[True], flagged, [True]])
    j = np.flatnonzero(padded[1:-2] & padded[2:-1] & ~padded[:-3] & ~padded[3:])  # j, j+1 flagged alone
    j = j[(j >= 1) & (j + 2 < len(gps))]
    before = (v[j] - v[j - 1]) / (t[j] - t[j - 1])
    after = (v[j + 2] - v[j + 1]) / (t[j + 2] - t[j + 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        kink = (v[j + 1] - v[j] + before * t[j] - after * t[j + 1]) / (before - after)
    placed = (kink > t[j]) & (kink < t[j + 1])
    start, end = window_s
    for fix in (j[placed], j[placed] + 1):
        steady[fix] = (kink[placed] < start[fix]) | (kink[placed] > end[fix])
    return steady


def doppler_correction(world_from_cam, t_key_s, gps: Gps, driving_m_s: float, speed_noise_m_s: float) -> np.ndarray:
    """Per-keyframe scale correction from GPS Doppler speed, log-linear between fixes.

    At each fix j where the car drives, r_j = (Doppler distance over a window around t_j) /
    (SfM distance over it), the window set by whichever sensor samples faster:

    - GPS slower than keyframes (1 Hz): t_j +- T/2, T the GPS period, against v_j T. The SfM
      speed is averaged over several keyframe steps (one step is 0.7% noisy on curvy_road, its
      1 s chords drift smoothly) against the Doppler speed (0.4% at 20 m/s).
    - GPS faster than keyframes (rear_end: 10 Hz against 0.3 s): from the keyframe before
      t_j - T/2 to the one after t_j + T/2, against the Doppler speed integrated over it. A
      window inside one keyframe interval measures only how the interpolation spreads that
      interval's distance, which across a stop is no measurement at all (rear_end: applied
      scale spread 57% -> 11%, fused RPE 0.041 -> 0.019 m). At 1 Hz the same widening lets the
      speed's linear interpolation between fixes in (intersection RPE 0.081 -> 0.129 m).

    log r is interpolated linearly to the keyframes and held beyond the first / last fix, so the
    scale changes smoothly at the rate GPS resolves it. A median over a window of fixes instead
    steps the scale wherever a fix enters the window, and the speed with it (curvy_road, real
    front end: fused RPE 0.19 -> 0.16 m, speed RMS 0.19 -> 0.14 m/s). Fixes whose window holds
    a kink of the speed (steady_speed) are skipped; ones where fewer than three fixes qualify."""
    half_s = gps.period_s / 2
    inside = (gps.t_s - half_s >= t_key_s[0]) & (gps.t_s + half_s <= t_key_s[-1])
    gps_is_faster = gps.period_s < float(np.median(np.diff(t_key_s)))
    if gps_is_faster:
        first = np.clip(np.searchsorted(t_key_s, gps.t_s - half_s, side="right") - 1, 0, len(t_key_s) - 1)
        last = np.clip(np.searchsorted(t_key_s, gps.t_s + half_s, side="left"), 0, len(t_key_s) - 1)
        start, end = t_key_s[first], t_key_s[last]
    else:
        start, end = gps.t_s - half_s, gps.t_s + half_s
    use = inside & (np.nan_to_num(gps.speed_m_s) > driving_m_s) & steady_speed(gps, (start, end), speed_noise_m_s)
    if use.sum() < 3:
        return np.ones(len(t_key_s))
    start, end = start[use], end[use]
    distance = along_track_m(world_from_cam)
    sfm = np.interp(end, t_key_s, distance) - np.interp(start, t_key_s, distance)
    if gps_is_faster:
        travelled = doppler_distance_m(gps, end) - doppler_distance_m(gps, start)
    else:
        travelled = gps.speed_m_s[use] * (end - start)
    return np.exp(np.interp(t_key_s, gps.t_s[use], np.log(travelled / sfm)))


def doppler_distance_m(gps: Gps, t_s: np.ndarray) -> np.ndarray:
    """Distance travelled from the first fix to ``t_s`` at the Doppler speed, linear between fixes
    (the exact integral of that piecewise-linear speed)."""
    v, t = np.nan_to_num(gps.speed_m_s), gps.t_s
    at_fix = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    i = np.clip(np.searchsorted(t, t_s, side="right") - 1, 0, len(t) - 2)
    tau = t_s - t[i]
    return at_fix[i] + v[i] * tau + 0.5 * (v[i + 1] - v[i]) / (t[i + 1] - t[i]) * tau**2


def speed_scale_scatter(world_from_cam, t_key_s, gps: Gps, driving_m_s: float) -> float | None:
    """Relative scatter (MAD sigma) of metric SfM speed against GPS Doppler speed while driving:
    a data-driven sigma for the SfM scale, including the Doppler noise, so it errs large."""
    _, ratio = speed_ratio(world_from_cam, t_key_s, gps, driving_m_s)
    if len(ratio) < 5:
        return None
    return float(MAD_TO_SIGMA * np.median(np.abs(ratio - np.median(ratio))))
