"""Every simulated vehicle's box projected into the dashcam frames through the estimated camera
pose, intrinsics and distortion: where physics puts the cars, drawn on the real video."""
from __future__ import annotations

import cv2
import numpy as np

from stages import geometry
from stages.compare.inputs import Inputs

BOX_STRIPS = ((0, 1, 2, 3, 0), (4, 5, 6, 7, 4), (0, 4), (1, 5), (2, 6), (3, 7))
"""The 12 edges of :meth:`SimVehicle.box_corners` as line strips: bottom, top, the four pillars."""
NEAR_M = 0.5
"""A box with a corner nearer than this in front of the camera (or behind it) is not drawn: the
OpenCV distortion polynomial folds points far outside the image back into it."""


def project_outlines(inputs: Inputs, frame_t_s: np.ndarray) -> list[dict[str, list[np.ndarray]]]:
    """Per frame, each visible vehicle's edges as pixel line strips; the ego (the camera's own
    car) is never drawn."""
    cam_from_world = geometry.invert(inputs.world_from_cam(frame_t_s))
    matrix, distortion = inputs.matrix(), inputs.distortion()
    out: list[dict[str, list[np.ndarray]]] = [{} for _ in frame_t_s]
    for vehicle in inputs.vehicles:
        if vehicle.name == inputs.ego:
            continue
        corners_world = geometry.transform_points(vehicle.world_from_vehicle(frame_t_s)[:, None], vehicle.box_corners()[None])
        corners_cam = geometry.transform_points(cam_from_world[:, None], corners_world)
        for k in np.flatnonzero(np.all(corners_cam[..., 2] > NEAR_M, axis=1)):
            pixels, _ = cv2.projectPoints(corners_cam[k], np.zeros(3), np.zeros(3), matrix, distortion)
            pixels = pixels[:, 0, :]
            if _overlaps_image(pixels, inputs.camera.width, inputs.camera.height):
                out[k][vehicle.name] = [pixels[list(strip)] for strip in BOX_STRIPS]
    return out


def _overlaps_image(pixels: np.ndarray, width: int, height: int) -> bool:
    lo, hi = pixels.min(axis=0), pixels.max(axis=0)
    return bool(hi[0] >= 0 and hi[1] >= 0 and lo[0] < width and lo[1] < height)


def draw_outlines(image: np.ndarray, outlines: dict[str, list[np.ndarray]], colours: dict[str, tuple[int, int, int]]) -> np.ndarray:
    """The outlines drawn on a copy of an RGB frame (for the side-by-side video)."""
    image = image.copy()
    for name, strips in outlines.items():
        cv2.polylines(image, [np.round(s).astype(np.int32) for s in strips], False, colours[name], 1, cv2.LINE_AA)
    return image
