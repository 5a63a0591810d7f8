"""Shared rigid-body maths: SE(3) poses as (..., 4, 4) arrays, their exponential map and exact
geodesic interpolation, Euler angles, and the closed-form similarity alignment of point sets.

Every function is vectorised over leading axes. Rotations use scipy's ``Rotation``; quaternions
are scalar-first (w, x, y, z) as in COLMAP.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

_SMALL_ANGLE_RAD = 1e-6  # below this the closed forms of V and V^-1 switch to their Taylor series


def wrap_angle(a_rad: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(a_rad) + np.pi) % (2 * np.pi) - np.pi


def pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 homogeneous poses from (..., 3, 3) rotations and (..., 3) translations."""
    rotation, translation = np.asarray(rotation, float), np.asarray(translation, float)
    out = np.zeros(np.broadcast_shapes(rotation.shape[:-2], translation.shape[:-1]) + (4, 4))
    out[..., :3, :3] = rotation
    out[..., :3, 3] = translation
    out[..., 3, 3] = 1.0
    return out


def pose_from_quaternion(q_wxyz: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Poses from scalar-first unit quaternions (n, 4) and translations (n, 3)."""
    return pose(Rotation.from_quat(np.asarray(q_wxyz, float), scalar_first=True).as_matrix(), translation)


def invert(poses: np.ndarray) -> np.ndarray:
    """Inverse of rigid poses: [R t]^-1 = [R^T, -R^T t]."""
    rt = np.swapaxes(poses[..., :3, :3], -1, -2)
    return pose(rt, -np.einsum("...ij,...j->...i", rt, poses[..., :3, 3]))


def transform_points(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply poses (..., 4, 4) to points (..., 3)."""
    return np.einsum("...ij,...j->...i", poses[..., :3, :3], points) + poses[..., :3, 3]


def _hat(w: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrices [w]x of (..., 3) vectors."""
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return out


def _left_jacobian_terms(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """a = (1 - cos t)/t^2 and b = (t - sin t)/t^3 of V = I + a W + b W^2 (series near zero)."""
    small = theta < _SMALL_ANGLE_RAD
    t = np.where(small, 1.0, theta)
    a = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(t)) / t**2)
    b = np.where(small, 1 / 6 - theta**2 / 120, (t - np.sin(t)) / t**3)
    return a, b


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """Exponential map of twists (..., 6) ordered [rotation w, translation v] (GTSAM's order)."""
    w, v = xi[..., :3], xi[..., 3:]
    theta = np.linalg.norm(w, axis=-1)
    a, b = _left_jacobian_terms(theta)
    W = _hat(w)
    V = np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)
    return pose(Rotation.from_rotvec(w.reshape(-1, 3)).as_matrix().reshape(W.shape), np.einsum("...ij,...j->...i", V, v))


def se3_log(poses: np.ndarray) -> np.ndarray:
    """Logarithm of poses as twists (..., 6) [w, v]; inverse of :func:`se3_exp` for angles < pi."""
    shape = poses.shape[:-2]
    w = Rotation.from_matrix(poses[..., :3, :3].reshape(-1, 3, 3)).as_rotvec().reshape(shape + (3,))
    theta = np.linalg.norm(w, axis=-1)
    a, b = _left_jacobian_terms(theta)
    W = _hat(w)
    V = np.eye(3) + a[..., None, None] * W + b[..., None, None] * (W @ W)
    return np.concatenate([w, np.linalg.solve(V, poses[..., :3, 3][..., None])[..., 0]], axis=-1)


def chain(first: np.ndarray, relative: np.ndarray) -> np.ndarray:
    """Poses T_0 = first, T_k+1 = T_k relative_k: relative motions integrated along a path."""
    out = [first]
    for step in relative:
        out.append(out[-1] @ step)
    return np.array(out)


def relative_steps(poses: np.ndarray) -> np.ndarray:
    """T_k^-1 T_k+1: each pose's motion to the next, in its own frame (the inverse of :func:`chain`)."""
    return invert(poses[:-1]) @ poses[1:]


def interpolate_poses(t_key_s: np.ndarray, poses: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Exact geodesic interpolation on SE(3): T(t) = T_k Exp(u Log(T_k^-1 T_k+1)), u in [0, 1].

    Constant body twist between keyframes (a screw motion: straight lines and circular arcs are
    reproduced exactly). Times outside the keyframes are clamped to the first / last pose.
    """
    t_s = np.clip(np.asarray(t_s, float), t_key_s[0], t_key_s[-1])
    k = np.clip(np.searchsorted(t_key_s, t_s, side="right") - 1, 0, len(t_key_s) - 2)
    u = (t_s - t_key_s[k]) / (t_key_s[k + 1] - t_key_s[k])
    step = se3_log(invert(poses[k]) @ poses[k + 1])
    return poses[k] @ se3_exp(u[:, None] * step)


def yaw_pitch_roll(rotation: np.ndarray) -> np.ndarray:
    """Intrinsic Z-Y-X Euler angles (yaw, pitch, roll) in radians of (..., 3, 3) rotations."""
    shape = rotation.shape[:-2]
    return Rotation.from_matrix(rotation.reshape(-1, 3, 3)).as_euler("ZYX").reshape(shape + (3,))


def rotation_z(yaw_rad: np.ndarray) -> np.ndarray:
    """Rotations about the z axis (..., 3, 3)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    out = np.zeros(np.shape(yaw_rad) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, -s, s, c, 1.0
    return out


def umeyama(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None, with_scale: bool = True):
    """Weighted least-squares similarity dst ~ s R src + t (Umeyama 1991), returns (s, R, t).

    Minimises sum w_i |dst_i - (s R src_i + t)|^2 over rotations (det R = +1, never a mirror),
    scale s > 0 (1 when ``with_scale`` is False) and translation t.
    """
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    cov = (xd * w[:, None]).T @ xs
    u, sing, vt = np.linalg.svd(cov)
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ d @ vt
    var_s = w @ np.sum(xs**2, axis=1)
    scale = float(np.trace(np.diag(sing) @ d) / var_s) if with_scale else 1.0
    return scale, rot, mu_d - scale * rot @ mu_s


def level_rotation(up: np.ndarray) -> np.ndarray:
    """The smallest rotation taking the direction ``up`` (3,) onto +z (Rodrigues)."""
    a = np.asarray(up, float) / np.linalg.norm(up)
    axis = np.cross(a, [0.0, 0.0, 1.0])
    sin_angle, cos_angle = np.linalg.norm(axis), a[2]
    if sin_angle < 1e-12:
        return np.eye(3) if cos_angle > 0 else np.diag([1.0, -1.0, -1.0])
    return Rotation.from_rotvec(axis / sin_angle * np.arctan2(sin_angle, cos_angle)).as_matrix()


def similarity_4dof(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None, with_scale: bool = True):
    """Weighted similarity with rotation about z only (yaw), for levelled data: returns (s, R, t).

    The gravity-aware alignment used in visual-inertial evaluation: with both point sets already
    level, roll and pitch are not estimated from the positions, so a straight (collinear) track
    cannot roll the result about its own axis. Yaw and scale are the closed-form 2-D Umeyama
    solution on the horizontal coordinates (s = 1 when ``with_scale`` is False); z takes the
    weighted mean offset. Never a mirror.
    """
    w = np.ones(len(src)) if weights is None else np.asarray(weights, float)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    xs, xd = src - mu_s, dst - mu_d
    dot = w @ (xs[:, 0] * xd[:, 0] + xs[:, 1] * xd[:, 1])
    cross = w @ (xs[:, 0] * xd[:, 1] - xs[:, 1] * xd[:, 0])
    yaw = np.arctan2(cross, dot)
    scale = float(np.hypot(dot, cross) / (w @ np.sum(xs[:, :2] ** 2, axis=1))) if with_scale else 1.0
    rot = rotation_z(yaw)
    return scale, rot, mu_d - scale * rot @ mu_s
