"""Offscreen MuJoCo rendering through a dashcam's lens, and H.264 video: shared by the compare
stage (the simulated dashcam view) and the sample generator (the clips themselves)."""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable, Mapping

import cv2
import imageio_ffmpeg
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

CV_FROM_MJ_CAM = np.diag([1.0, -1.0, -1.0])
"""MuJoCo cameras look along -z with +y up; OpenCV along +z with +y down."""
VIDEO_CRF = 22
DASHCAM = "dashcam"

# imageio-ffmpeg starts ffmpeg with preexec_fn=os.setpgrp, and a fork that runs Python in the child
# can hang it for good when another thread holds CPython's thread-state lock at that instant (the
# child waits for it to re-initialise its thread states): a compare stage of the test suite hung
# so (imageio-ffmpeg #58). Its own switch starts ffmpeg without it; Ctrl-C then reaches ffmpeg
# too, which ends with the interrupted stage.
os.environ.setdefault("IMAGEIO_FFMPEG_NO_PREVENT_SIGINT", "1")


def mj_quat(rotation: np.ndarray) -> np.ndarray:
    """MuJoCo's scalar-first quaternion of a rotation matrix."""
    q = Rotation.from_matrix(rotation).as_quat()
    return np.array([q[3], q[0], q[1], q[2]])


class Lens:
    """The pinhole render and the warp onto the camera's (possibly distorted) image.

    Without distortion and with the principal point at the image centre the render is the image.
    Otherwise the pinhole image is rendered larger (same focal length, principal point at its
    centre) so every output pixel, traced back through the OpenCV model, lands inside it;
    cv2.remap then resamples it.
    """

    def __init__(self, width: int, height: int, matrix: np.ndarray, distortion):
        self.size = (width, height)
        matrix = np.asarray(matrix, float)
        fx, fy = float(matrix[0, 0]), float(matrix[1, 1])  # Python floats keep the float32 maps float32 (NEP 50)
        distortion = np.array(distortion, float)
        centred = np.allclose(matrix[:2, 2], [(width - 1) / 2, (height - 1) / 2])
        self.maps = None
        if not np.any(distortion) and centred:
            self.render_size = self.size
        else:
            u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
            pixels = np.stack([u.ravel(), v.ravel()], -1)[:, None, :]
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
            normal = cv2.undistortPoints(pixels, matrix, distortion, None, np.eye(3), np.eye(3), criteria)[:, 0, :]
            half_w = int(np.ceil(np.abs(normal[:, 0]).max() * fx)) + 2
            half_h = int(np.ceil(np.abs(normal[:, 1]).max() * fy)) + 2
            self.render_size = (2 * half_w, 2 * half_h)
            # the render's principal point is its centre, (size - 1) / 2 in pixel-centre coordinates
            map_x = (normal[:, 0] * fx + half_w - 0.5).reshape(height, width)
            map_y = (normal[:, 1] * fy + half_h - 0.5).reshape(height, width)
            self.maps = (map_x.astype(np.float32), map_y.astype(np.float32))
        self.fovy_deg = float(np.degrees(2 * np.arctan(self.render_size[1] / 2 / fy)))

    def warp(self, image: np.ndarray) -> np.ndarray:
        if self.maps is None:
            return image
        return cv2.remap(image, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def with_dashcam(spec: mujoco.MjSpec, lens: Lens) -> mujoco.MjSpec:
    """The model with a mocap body carrying the dashcam, and an offscreen buffer as large as the
    lens renders (a model file names only the size its own author needed)."""
    body = spec.worldbody.add_body(name=DASHCAM, mocap=True)
    body.add_camera(name=DASHCAM, fovy=lens.fovy_deg)
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, lens.render_size[0])
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, lens.render_size[1])
    return spec


class DashcamRenderer:
    """Frames (RGB uint8) of a model with :func:`with_dashcam`'s camera, through ``lens``."""

    def __init__(self, model: mujoco.MjModel, lens: Lens):
        self.model, self.lens = model, lens
        self.renderer = mujoco.Renderer(model, height=lens.render_size[1], width=lens.render_size[0])
        self.mocap = model.body_mocapid[model.body(DASHCAM).id]

    def render(self, data: mujoco.MjData, world_from_cam: np.ndarray) -> np.ndarray:
        """One frame from an OpenCV camera pose; ``data`` holds the rest of the world's state."""
        data.mocap_pos[self.mocap] = world_from_cam[:3, 3]
        data.mocap_quat[self.mocap] = mj_quat(world_from_cam[:3, :3] @ CV_FROM_MJ_CAM)
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)
        self.renderer.update_scene(data, camera=DASHCAM)
        return self.lens.warp(self.renderer.render())

    def close(self) -> None:
        self.renderer.close()


def write_video(
    path: Path, frames: Iterable[np.ndarray], size: tuple[int, int], fps: float, metadata: Mapping[str, str] | None = None, preset: str = "medium"
) -> int:
    """H.264 (yuv420p, constant ``fps``) mp4 of RGB frames; returns the number of frames written.
    ``preset`` is x264's speed/size trade-off (same quality, CRF 22)."""
    tags = [arg for key, value in (metadata or {}).items() for arg in ("-metadata", f"{key}={value}")]
    writer = imageio_ffmpeg.write_frames(
        str(path),
        size,
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        quality=None,
        macro_block_size=8,
        ffmpeg_log_level="error",
        output_params=["-crf", str(VIDEO_CRF), "-preset", preset, "-movflags", "+faststart", *tags],
    )
    writer.send(None)
    count = 0
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
        count += 1
    writer.close()
    return count

