"""SfM keyframe poses against the camera ground truth of a sample clip."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from stages.artifacts import KeyframePoses
from stages.geometry import invert, umeyama


@dataclass
class PoseErrors:
    """SfM keyframe poses against ground truth, after a similarity alignment."""

    keyframes: int
    centre_rms_m: float
    centre_rms_fraction_of_path: float
    rotation_rms_deg: float
    scale: float


def pose_errors(poses: KeyframePoses, world_from_cam_true: np.ndarray, model: int = 0) -> PoseErrors:
    """Camera-centre and rotation errors of one model's poses against true world_from_cam poses.

    Centres are aligned by a similarity (Umeyama); the rotation error is measured after the
    best global rotation between estimated and true orientations (their chordal mean), because
    a near-straight path leaves the centre alignment's roll about the path poorly determined.
    """
    mine = poses.of_model(model)
    frames = mine.frame
    world_from_cam = invert(mine.cam_from_world)
    true = world_from_cam_true[frames]
    scale, rotation, translation = umeyama(world_from_cam[:, :3, 3], true[:, :3, 3])
    centres = scale * world_from_cam[:, :3, 3] @ rotation.T + translation
    centre_rms = float(np.sqrt(np.mean(np.sum((centres - true[:, :3, 3]) ** 2, axis=1))))
    offsets = Rotation.from_matrix(true[:, :3, :3] @ np.swapaxes(world_from_cam[:, :3, :3], 1, 2))
    residual = offsets.mean().inv() * offsets
    path_m = float(np.sum(np.linalg.norm(np.diff(true[:, :3, 3], axis=0), axis=1)))
    return PoseErrors(
        keyframes=len(frames),
        centre_rms_m=centre_rms,
        centre_rms_fraction_of_path=centre_rms / path_m,
        rotation_rms_deg=float(np.degrees(np.sqrt(np.mean(residual.magnitude() ** 2)))),
        scale=scale,
    )
