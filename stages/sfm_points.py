"""The 3-D points of an SfM model (``sfm/model/<id>/``, COLMAP's binary format, read with
pycolmap), for the stages that read them: fuse (the road plane, survey anchoring) and compare (the 3D view),
and where the estimated trajectory places them."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages import geometry
from stages.artifacts import Run, damaged_artifact
from stages.columns import Columns


@dataclass(frozen=True)
class SfmPoints(Columns):
    """The 3-D points of ``sfm/model/<id>/`` in model units, with their colours and how many
    images see each."""

    xyz: np.ndarray
    rgb: np.ndarray
    track_length: np.ndarray


def read_sfm_points(run: Run, model_id: int) -> SfmPoints:
    """The points of one SfM model (none when its folder is absent)."""
    folder = run.path("sfm", f"model/{model_id}")
    if not folder.is_dir():
        return SfmPoints(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, int))
    import pycolmap

    with damaged_artifact(folder):
        points = list(pycolmap.Reconstruction(str(folder)).points3D.values())
    return SfmPoints(
        np.array([p.xyz for p in points]).reshape(-1, 3),
        np.array([p.color for p in points], np.uint8).reshape(-1, 3),
        np.array([p.track.length() for p in points], int),
    )


MIN_POINT_VIEWS = 3
"""A point seen by fewer keyframes is too poorly triangulated to place."""
MAX_POINT_RANGE_M = 80.0
"""Farther from its nearest keyframe than this, a point's depth is mostly noise."""


def placed_in_world(points: SfmPoints, model_world_from_cam: np.ndarray, world_from_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points seen by at least MIN_POINT_VIEWS keyframes and within MAX_POINT_RANGE_M of
    their nearest keyframe, in metres: in that camera's frame, scaled by the local ratio of the
    estimated to the model's camera steps, then through the estimated pose ``world_from_cam``
    (one per keyframe of ``model_world_from_cam``). One Sim3 per model would leave the points off
    the estimated path wherever the model's scale drifts. Returns the (m, 3) placed points, their
    rows in ``points`` and each one's nearest keyframe."""
    from scipy.spatial import cKDTree

    rows = np.flatnonzero(points.track_length >= MIN_POINT_VIEWS)
    if len(model_world_from_cam) < 3 or not len(rows):
        return np.zeros((0, 3)), np.zeros(0, int), np.zeros(0, int)
    model_centres = model_world_from_cam[:, :3, 3]
    step_model = np.linalg.norm(np.gradient(model_centres, axis=0), axis=1)
    step_world = np.linalg.norm(np.gradient(world_from_cam[:, :3, 3], axis=0), axis=1)
    moving = step_model > 1e-6 * np.linalg.norm(np.ptp(model_centres, axis=0))
    ratio = np.divide(step_world, step_model, out=np.full_like(step_world, np.nan), where=moving)
    scale = np.where(np.isfinite(ratio), ratio, np.nanmedian(ratio) if np.isfinite(ratio).any() else np.nan)
    xyz = points.xyz[rows]
    nearest = cKDTree(model_centres).query(xyz)[1]
    in_cam = scale[nearest, None] * geometry.transform_points(geometry.invert(model_world_from_cam)[nearest], xyz)
    near = np.isfinite(in_cam).all(axis=1) & (np.linalg.norm(in_cam, axis=1) <= MAX_POINT_RANGE_M)
    return geometry.transform_points(world_from_cam[nearest[near]], in_cam[near]), rows[near], nearest[near]
