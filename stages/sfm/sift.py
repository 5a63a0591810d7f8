"""The baseline matcher: COLMAP's own SIFT features on the keyframe images, matched sequentially."""
from __future__ import annotations

from pathlib import Path

import cv2
import pycolmap

from stages.sfm.config import SfmConfig
from stages.sfm.database import image_name, seeded_two_view_options
from stages.video import iter_frames


def write_sift_matches(db_path: Path, image_dir: Path, camera: pycolmap.Camera, video: Path, keyframes: list[int], cfg: SfmConfig) -> int:
    """COLMAP's SIFT on the keyframe images, matched sequentially over the same window."""
    wanted = set(keyframes)
    image_dir.mkdir(parents=True, exist_ok=True)
    for k, frame in enumerate(iter_frames(video)):
        if k in wanted:
            cv2.imwrite(str(image_dir / image_name(k)), frame)
    reader = pycolmap.ImageReaderOptions(camera_model=camera.model.name, camera_params=",".join(map(str, camera.params)))
    pycolmap.extract_features(str(db_path), str(image_dir), [image_name(k) for k in keyframes], pycolmap.CameraMode.SINGLE, reader)
    pycolmap.match_sequential(
        str(db_path), pycolmap.FeatureMatchingOptions(), pycolmap.SequentialPairingOptions(overlap=cfg.match_window),
        seeded_two_view_options(cfg.seed),
    )
    return len(keyframes)
