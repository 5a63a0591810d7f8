"""KLT tracks into a COLMAP database: a camera, a rig and an image per keyframe, the tracks'
observations as keypoints, matches along the tracks, and COLMAP's two-view geometry."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pycolmap

from stages.artifacts import CameraRecord
from stages.sfm.config import SfmConfig
from stages.sfm.keyframes import TrackTable

# COLMAP puts the centre of the top-left pixel at (0.5, 0.5); OpenCV (KLT, camera files) at (0, 0).
COLMAP_FROM_OPENCV_PX = 0.5


def colmap_camera(camera: CameraRecord) -> pycolmap.Camera:
    """The camera file as a COLMAP camera (params in COLMAP's order for the model)."""
    cx, cy = camera.cx + COLMAP_FROM_OPENCV_PX, camera.cy + COLMAP_FROM_OPENCV_PX
    focal = [camera.fx] if camera.model.startswith("SIMPLE") or camera.model == "RADIAL" else [camera.fx, camera.fy]
    params = focal + [cx, cy] + list(camera.distortion)
    return pycolmap.Camera(
        camera_id=1, model=camera.model, width=camera.width, height=camera.height, params=params,
        has_prior_focal_length=camera.calibrated,
    )  # fmt: skip


def image_name(frame: int) -> str:
    return f"frame_{frame:06d}.png"


def write_images_and_rig(db: pycolmap.Database, camera: pycolmap.Camera, keyframes: list[int]) -> None:
    """One camera, one rig, and an image with its frame per keyframe (COLMAP >= 3.12 data model)."""
    db.write_camera(camera, use_camera_id=True)
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, camera.camera_id))
    db.write_rig(rig, use_rig_id=True)
    for image_id, k in enumerate(keyframes, start=1):
        image = pycolmap.Image(name=image_name(k), camera_id=camera.camera_id, image_id=image_id)
        db.write_image(image, use_image_id=True)
        frame = pycolmap.Frame(rig_id=1, frame_id=image_id)
        frame.add_data_id(image.data_id)
        db.write_frame(frame, use_frame_id=True)


def seeded_two_view_options(seed: int) -> pycolmap.TwoViewGeometryOptions:
    """Two-view RANSAC with a fixed seed: COLMAP's default (-1) seeds it from the clock."""
    options = pycolmap.TwoViewGeometryOptions()
    options.ransac.random_seed = seed
    return options


def write_klt_matches(db_path: Path, camera: pycolmap.Camera, tracks: TrackTable, keyframes: list[int], cfg: SfmConfig) -> int:
    """KLT observations as keypoints; matches between keyframes within the window along tracks."""
    per_key = [tracks.at(k) for k in keyframes]
    pairs = 0
    with pycolmap.Database.open(str(db_path)) as db:
        write_images_and_rig(db, camera, keyframes)
        for image_id, (_, xy) in enumerate(per_key, start=1):
            db.write_keypoints(image_id, (xy + COLMAP_FROM_OPENCV_PX).astype(np.float32))
        for i in range(len(keyframes)):
            for j in range(i + 1, min(i + 1 + cfg.match_window, len(keyframes))):
                _, a, b = np.intersect1d(per_key[i][0], per_key[j][0], assume_unique=True, return_indices=True)
                if len(a) >= cfg.min_pair_matches:
                    db.write_matches(i + 1, j + 1, np.column_stack([a, b]).astype(np.uint32))
                    pairs += 1
    pycolmap.geometric_verification(
        str(db_path), pycolmap.GeometricVerifierOptions(), pycolmap.ExistingMatchedPairingOptions(),
        seeded_two_view_options(cfg.seed),
    )  # fmt: skip
    return pairs


def inlier_ratio(db_path: Path) -> tuple[float, int]:
    with pycolmap.Database.open(str(db_path)) as db:
        matches = sum(len(m) for m in db.read_all_matches()[1]) if db.num_matches() else 0
        inliers = db.num_inlier_matches()
        verified = db.num_verified_image_pairs()
    return (inliers / matches if matches else float("nan")), verified
