"""Robust gravity-aware similarity of a metric SfM model onto the GPS antenna fixes: levelled,
then a 4-DoF Sim3 (yaw, scale, translation) fitted by Huber IRLS with an outlier gate.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages import geometry, robust
from stages.errors import InputError
from stages.fuse.inputs import Gps, Rig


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
        weights = robust.huber_weights(r, huber_k) * inlier / sigma**2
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
