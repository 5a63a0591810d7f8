"""The camera file: intrinsics, distortion, mount on the vehicle, GPS antenna lever arm.

``camera.yaml`` (and the ``ingest/camera.json`` artifact, which has the same fields, resolved)::

    model: OPENCV            # a COLMAP camera model: PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV
    width: 640
    height: 360
    fx: 457.3                # focal lengths and principal point in pixels; or give
    fy: 457.3                #   hfov_deg instead and they are guessed (sfm refines them)
    cx: 320.0
    cy: 180.0
    distortion: [k1, k2, p1, p2]   # COLMAP's extra parameters for the model
    mount:
      position_m: [1.9, 0.0, 1.3]  # optical centre in the vehicle frame (x fwd, y left, z up),
                                   # from the reference point (rear-axle centre on the ground)
      rpy_deg: [0.0, 4.0, 0.0]     # roll, pitch (+ looks down), yaw (+ looks left)
    gps_antenna_m: [1.2, 0.0, 1.45]  # antenna in the vehicle frame (lever arm), optional
    hood_mask_rows: 0              # image rows at the bottom hidden by the hood/dashboard
"""
from __future__ import annotations

import math
from dataclasses import field
from typing import Annotated

import numpy as np
from pydantic import Field, NonNegativeInt, PositiveFloat
from scipy.spatial.transform import Rotation

from stages.config import FieldProblem, OpenAngle, stage_config

DISTORTION_PARAMS = {"PINHOLE": 0, "SIMPLE_PINHOLE": 0, "SIMPLE_RADIAL": 1, "RADIAL": 2, "OPENCV": 4}

# Columns are the OpenCV camera axes (x right, y down, z forward) in the vehicle frame
# (x forward, y left, z up) for a camera looking straight ahead.
VEHICLE_FROM_FORWARD_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

ImageSize = Annotated[int, Field(gt=0, le=16384)]
"""Pixels along one side of the image (16K is beyond any dashcam)."""


@stage_config
class Mount:
    position_m: tuple[float, float, float] = (0.0, 0.0, 1.3)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def vehicle_from_cam(self) -> np.ndarray:
        """4x4 pose of the camera (OpenCV axes) in the vehicle frame."""
        roll, pitch, yaw = np.radians(self.rpy_deg)
        tilt = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        pose = np.eye(4)
        pose[:3, :3] = tilt @ VEHICLE_FROM_FORWARD_CAM
        pose[:3, 3] = self.position_m
        return pose


@stage_config
class CameraSpec:
    width: ImageSize
    height: ImageSize
    model: str = "OPENCV"
    fx: PositiveFloat | None = None
    fy: PositiveFloat | None = None
    cx: float | None = None
    """Principal point in pixels, OpenCV convention: inside the image, -0.5 .. width - 0.5."""
    cy: float | None = None
    hfov_deg: OpenAngle | None = None
    """Horizontal field of view, used to guess the focal length when fx is not given."""
    distortion: list[float] = field(default_factory=list)
    mount: Mount = field(default_factory=Mount)
    gps_antenna_m: tuple[float, float, float] | None = None
    hood_mask_rows: NonNegativeInt = 0

    def __post_init__(self):
        if self.model not in DISTORTION_PARAMS:
            raise FieldProblem("model", f"'{self.model}' is not one of {sorted(DISTORTION_PARAMS)}")
        if len(self.distortion) not in (0, DISTORTION_PARAMS[self.model]):
            raise FieldProblem(
                "distortion", f"distortion has {len(self.distortion)} values; model {self.model} takes "
                f"{DISTORTION_PARAMS[self.model]}",
            )  # fmt: skip
        if self.fx is None and self.hfov_deg is None:
            raise FieldProblem("fx", "give either fx (calibrated) or hfov_deg (a field-of-view guess)")
        # The image spans -0.5 .. size - 0.5 px: OpenCV puts the top-left pixel's centre at 0.
        for name, value, size in (("cx", self.cx, self.width), ("cy", self.cy, self.height)):
            if value is not None and not -0.5 <= value <= size - 0.5:
                raise FieldProblem(name, f"{value:g} px lies outside the image (-0.5 .. {size - 0.5:g} px)")
        if self.hood_mask_rows >= self.height:
            raise FieldProblem("hood_mask_rows", f"{self.hood_mask_rows} rows hide the whole {self.height}-row image")

    @property
    def calibrated(self) -> bool:
        return self.fx is not None

    def intrinsics(self) -> tuple[float, float, float, float]:
        """fx, fy, cx, cy in pixels; from the field-of-view guess when uncalibrated."""
        fx = self.fx if self.fx is not None else self.width / 2 / math.tan(math.radians(self.hfov_deg) / 2)
        fy = self.fy if self.fy is not None else fx
        cx = self.cx if self.cx is not None else self.width / 2
        cy = self.cy if self.cy is not None else self.height / 2
        return fx, fy, cx, cy

    def distortion_params(self) -> list[float]:
        return list(self.distortion) or [0.0] * DISTORTION_PARAMS[self.model]

    def matrix(self) -> np.ndarray:
        fx, fy, cx, cy = self.intrinsics()
        return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
