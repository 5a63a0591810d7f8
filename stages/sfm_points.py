"""The 3-D points of an SfM model (``sfm/model/<id>/``, COLMAP's binary format, read with
pycolmap), for the stages that read them: fuse (the road plane) and compare (the 3D view)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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
