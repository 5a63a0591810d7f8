"""The graph's nodes and the motion between them: a node at every output frame and GPS epoch, the
SfM pose covering each node (spline-interpolated, interpolate.py), the SfM keyframe steps as
between-factors, and the motion prior per node pair (SfM rotation where a model covers it,
non-holonomic and planar elsewhere; graph.py adds the factors).
"""
from __future__ import annotations

import numpy as np

from stages import geometry
from stages.fuse import interpolate
from stages.fuse.align import MetricModel
from stages.fuse.config import FuseConfig
from stages.fuse.inputs import Gps, Rig

KEY_GAP_FACTOR = 3.0
"""SfM keyframe intervals longer than this many times the median are bridged like gaps."""


def sfm_steps(node_t_s: np.ndarray, models: list[MetricModel], gps: Gps, rig: Rig, cfg: FuseConfig) -> list:
    """Between-keyframe relative vehicle motion of every aligned model, on the matching nodes.

    A scale error persists over about ``scale_window_s``, so each step's sigma is inflated by
    sqrt(keyframes per window): independent per-step errors then sum to the correlated error
    of a whole window, sigma_rel x window length, instead of averaging away.
    """
    cam_from_vehicle = geometry.invert(rig.vehicle_from_cam)
    steps = []
    for m in models:
        node = nearest(node_t_s, m.model.t_s)
        world_from_vehicle = m.alignment.world_from_cam @ cam_from_vehicle
        rel = geometry.relative_steps(world_from_vehicle)
        length = np.linalg.norm(rel[:, :3, 3], axis=1)
        per_window = max(1.0, cfg.scale_window_s / float(np.median(np.diff(m.model.t_s))))
        rel_sigma = m.step_rel_sigma(gps, cfg.sfm_scale_sigma) * np.sqrt(per_window)
        sigma_t = np.hypot(rel_sigma * length, cfg.sfm_floor_sigma_m)
        steps += [
            (int(node[k]), int(node[k + 1]), rel[k], cfg.sfm_rotation_sigma_rad, float(sigma_t[k]))
            for k in range(len(rel))
            if node[k + 1] > node[k]
        ]
    return steps


def sfm_coverage(node_t_s: np.ndarray, models: list[MetricModel], rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-from-vehicle of the Sim3-aligned SfM at each node (spline-interpolated between
    keyframes, interpolate.py), the rank of the model covering it (-1: none; the largest model wins overlaps),
    and whether its keyframe interval is short enough to trust the interpolated translation.

    A keyframe interval longer than KEY_GAP_FACTOR x the model's median is not: parallax-chosen
    keyframes thin out when the car slows or stops, and a constant twist across a stop is
    wrong. Its rotation still is (and the interval's end-to-end SfM factor still holds).
    """
    poses = np.tile(np.eye(4), (len(node_t_s), 1, 1))
    owner = np.full(len(node_t_s), -1)
    short = np.zeros(len(node_t_s), bool)
    for rank, m in reversed(list(enumerate(models))):
        inside = (node_t_s >= m.model.t_s[0]) & (node_t_s <= m.model.t_s[-1])
        k = np.clip(np.searchsorted(m.model.t_s, node_t_s, side="right") - 1, 0, len(m.model.t_s) - 2)
        interval = np.diff(m.model.t_s)
        wfc = interpolate.smooth_poses(m.model.t_s, m.alignment.world_from_cam, node_t_s[inside], KEY_GAP_FACTOR)
        poses[inside] = wfc @ geometry.invert(rig.vehicle_from_cam)
        owner[inside] = rank
        short[inside] = interval[k[inside]] <= KEY_GAP_FACTOR * np.median(interval)
    return poses, owner, short


def motion_steps(node_t_s, init, owner, short, forward_m, forward_sigma_m, models, gps, cfg: FuseConfig):
    """Motion prior per node pair. Inside a model: the SfM relative rotation interpolated between
    keyframes (sigma of one keyframe step scaled by sqrt of the step's share), and within short
    keyframe intervals its translation too (forward sigma that of the model's scale). Elsewhere:
    identity rotation, and no sideways or vertical motion with the forward step from GPS speed.
    Also returns where the step's translation is SfM's (there the GPS speed gets its own factor)."""
    dt = np.diff(node_t_s)
    sfm_rel = geometry.relative_steps(init)
    rotating = (owner[:-1] >= 0) & (owner[:-1] == owner[1:])
    moving = rotating & short[:-1] & short[1:]
    steps = geometry.pose(np.where(rotating[:, None, None], sfm_rel[:, :3, :3], np.eye(3)), np.zeros((len(dt), 3)))
    steps[:, 0, 3] = forward_m
    steps[moving, :3, 3] = sfm_rel[moving, :3, 3]
    sigma_fwd = forward_sigma_m.copy()
    # yaw as a random walk, but never faster per step than a car turns (the walk is loose over
    # seconds, so GPS shapes turns, and tight over a frame, so a sliding car does not spin)
    yaw_sigma = np.minimum(cfg.yaw_rad_rt_s * np.sqrt(dt), cfg.max_yaw_rate_rad_s * dt)
    rot_sigma = np.column_stack([cfg.tilt_rad_rt_s * np.sqrt(dt)] * 2 + [yaw_sigma])
    for rank, m in enumerate(models):
        key_dt = float(np.median(np.diff(m.model.t_s)))
        own = rotating & (owner[:-1] == rank)
        rot_sigma[own] = cfg.sfm_rotation_sigma_rad * np.sqrt(dt[own] / key_dt)[:, None]
        own &= moving
        rel = float(np.median(m.step_rel_sigma(gps, cfg.sfm_scale_sigma))) * np.sqrt(max(1.0, cfg.scale_window_s / key_dt))
        sigma_fwd[own] = np.hypot(rel * np.abs(steps[own, 0, 3]), cfg.sfm_floor_sigma_m * np.sqrt(dt[own] / key_dt))
    return steps, rot_sigma, sigma_fwd, moving


def nearest(sorted_t_s: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Index of the nearest element of ``sorted_t_s`` to each of ``t_s``."""
    right = np.clip(np.searchsorted(sorted_t_s, t_s), 1, len(sorted_t_s) - 1)
    return np.where(np.abs(sorted_t_s[right - 1] - t_s) <= np.abs(sorted_t_s[right] - t_s), right - 1, right)


def node_times(out_t_s: np.ndarray, gps_t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes at every output time and every GPS epoch (a fix within 1 ms of a frame shares it)."""
    extra = gps_t_s[np.abs(out_t_s[nearest(out_t_s, gps_t_s)] - gps_t_s) > 1e-3]
    nodes = np.unique(np.concatenate([out_t_s, extra]))
    return nodes, nearest(nodes, out_t_s), nearest(nodes, gps_t_s)
