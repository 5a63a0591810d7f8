"""Synthetic SfM from a clip's true camera poses, with the faults of real monocular SfM: an
unknown similarity per model, a slowly drifting local scale, small pose noise, keyframes chosen
by parallax, unregistered spans that split the clip into models, and road points below the
camera (plus off-road clutter). Written as ``sfm/poses.csv`` and ``sfm/model/<id>/``, exactly
what the sfm stage writes, so fuse runs on it unchanged. For tests and the bench."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from stages import geometry
from stages.artifacts import KeyframePoses, Run, write_keyframe_poses
from stages.spans import true_runs


@dataclass(frozen=True)
class SfmFaults:
    keyframe_spacing_m: float = 1.0
    """A new keyframe once the camera moved this far (parallax); none while standing still."""
    scale_drift: float = 0.08
    """Amplitude of the relative local-scale wander (+-8% as measured on a rendered clip)."""
    drift_period_s: float = 20.0
    rotation_noise_rad: float = 0.001
    step_noise: float = 0.003
    """Relative noise on each keyframe step."""
    direction_noise_rad: float = 0.0
    """Noise of each keyframe step's direction about the vertical: the sideways noise of real SfM
    (0.09-0.33 deg of apparent slip measured on the sample clips), which its rotation does not share."""
    dropped: tuple[tuple[float, float], ...] = ()
    """Video-time spans SfM fails to register; each splits the track into another model."""
    road_points_per_keyframe: int = 40
    clutter_fraction: float = 0.3
    point_noise_per_depth: float = 0.004
    """Triangulation noise of a point as a fraction of its depth."""


def keyframes(t_s: np.ndarray, world_from_cam: np.ndarray, spacing_m: float) -> np.ndarray:
    """Indices of keyframes: the first frame, each frame ``spacing_m`` from the last keyframe, and
    the last frame (mapping registers the clip's end)."""
    centres = world_from_cam[:, :3, 3]
    keep, last = [0], centres[0]
    for i in range(1, len(t_s)):
        if np.linalg.norm(centres[i] - last) >= spacing_m:
            keep.append(i)
            last = centres[i]
    return np.unique(keep + [len(t_s) - 1])


def drifting(t_s: np.ndarray, world_from_cam: np.ndarray, faults: SfmFaults, rng) -> tuple[np.ndarray, np.ndarray]:
    """Poses whose steps are scaled by lambda(t) = 1 + a sin(2 pi t / T + phi) (and noised); lambda."""
    phase = rng.uniform(0, 2 * np.pi)
    lam = 1 + faults.scale_drift * np.sin(2 * np.pi * t_s / faults.drift_period_s + phase)
    centres = world_from_cam[:, :3, 3]
    steps = np.diff(centres, axis=0) * (0.5 * (lam[1:] + lam[:-1]))[:, None]
    steps *= 1 + faults.step_noise * rng.standard_normal((len(steps), 1))
    if faults.direction_noise_rad:  # drawn only when asked for, so other fakes stay as they were
        turn = geometry.rotation_z(faults.direction_noise_rad * rng.standard_normal(len(steps)))
        steps = np.einsum("kij,kj->ki", turn, steps)
    out = world_from_cam.copy()
    out[:, :3, 3] = centres[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    noise = Rotation.from_rotvec(faults.rotation_noise_rad * rng.standard_normal((len(t_s), 3))).as_matrix()
    out[:, :3, :3] = world_from_cam[:, :3, :3] @ noise
    return out, lam


def in_view(world_from_vehicle: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(points, keyframes) mask: the point lies 4-20 m ahead within the camera's lateral cone."""
    local = np.einsum("kji,pkj->pki", world_from_vehicle[:, :3, :3], points[:, None, :] - world_from_vehicle[None, :, :3, 3])
    return (local[..., 0] > 4) & (local[..., 0] < 20) & (np.abs(local[..., 1]) < 0.6 * local[..., 0])


def scene_points(true_wfc, drifted_wfc, lam, vehicle_from_cam, faults: SfmFaults, rng) -> np.ndarray:
    """Road points 4-20 m ahead (z = 0 under the car) and clutter beside the road, placed in the
    drifting frame with the mean local scale of the keyframes that see them (as bundle adjustment
    makes a point agree with its observers), around the middle observer."""
    world_from_vehicle = true_wfc @ geometry.invert(vehicle_from_cam)
    n = faults.road_points_per_keyframe
    local = np.column_stack([rng.uniform(4, 20, n * len(true_wfc)), rng.uniform(-3, 3, n * len(true_wfc)), np.zeros(n * len(true_wfc))])
    clutter = rng.random(len(local)) < faults.clutter_fraction
    local[clutter, 1] = rng.choice([-1, 1], clutter.sum()) * rng.uniform(4, 10, clutter.sum())
    local[clutter, 2] = rng.uniform(0, 4, clutter.sum())
    world = geometry.transform_points(np.repeat(world_from_vehicle, n, axis=0), local)
    seen = in_view(world_from_vehicle, world)
    seen[np.arange(len(world)), np.repeat(np.arange(len(true_wfc)), n)] = True
    ref = np.array([np.flatnonzero(row)[row.sum() // 2] for row in seen], dtype=int)
    lam_p = (seen @ lam) / seen.sum(axis=1)
    depth = np.linalg.norm(world - true_wfc[ref, :3, 3], axis=1, keepdims=True)
    world = world + faults.point_noise_per_depth * depth * rng.standard_normal(world.shape)
    return drifted_wfc[ref, :3, 3] + lam_p[:, None] * (world - true_wfc[ref, :3, 3])


def write_model(run: Run, model_id: int, points: np.ndarray) -> None:
    import pycolmap

    rec = pycolmap.Reconstruction()
    for p in points:
        rec.add_point3D(p, pycolmap.Track(), np.zeros(3, np.uint8))
    folder = run.path("sfm", f"model/{model_id}")
    folder.mkdir(parents=True, exist_ok=True)
    rec.write(str(folder))


def write_synthetic_sfm(run: Run, frame_t_s, true_world_from_cam, vehicle_from_cam, faults: SfmFaults, seed: int) -> dict:
    """Write sfm/poses.csv and sfm/model/<id>/ from true camera poses; returns the truth of the fake
    (per-model similarity scale, keyframe count) for tests."""
    rng = np.random.default_rng(seed)
    key = keyframes(frame_t_s, true_world_from_cam, faults.keyframe_spacing_m)
    dropped = np.zeros(len(key), bool)
    for a, b in faults.dropped:
        dropped |= (frame_t_s[key] >= a) & (frame_t_s[key] <= b)
    rows, truth = [], {}
    for model_id, (start, stop) in enumerate(true_runs(~dropped)):  # each registered stretch is a model
        idx = key[start:stop]
        if len(idx) < 2:
            continue
        true = true_world_from_cam[idx]
        drifted, lam = drifting(frame_t_s[idx], true, faults, rng)
        points = scene_points(true, drifted, lam, vehicle_from_cam, faults, rng)
        s = rng.uniform(0.1, 10.0)  # model units per metre
        rot = Rotation.random(random_state=rng).as_matrix()
        shift = rng.normal(0, 100, 3)
        model_from_world = lambda x: s * (x - shift) @ rot  # noqa: E731  (x_m = s R^T (x - t))
        model_wfc = drifted.copy()
        model_wfc[:, :3, :3] = rot.T @ drifted[:, :3, :3]
        model_wfc[:, :3, 3] = model_from_world(drifted[:, :3, 3])
        write_model(run, model_id, model_from_world(points))
        cfw = geometry.invert(model_wfc)
        q = Rotation.from_matrix(cfw[:, :3, :3]).as_quat(scalar_first=True)
        rows.append(KeyframePoses(idx, frame_t_s[idx], np.full(len(idx), model_id), q, cfw[:, :3, 3]))
        truth[model_id] = {"units_per_m": s, "keyframes": len(idx)}
    write_keyframe_poses(run, KeyframePoses.concatenate(rows))
    return truth
