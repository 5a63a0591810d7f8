"""Rendering a clip: the world and vehicles as MJCF, MuJoCo offscreen frames from the ego
camera, optional lens distortion and hood, and an H.264 mp4 through imageio-ffmpeg."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterator

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import imageio_ffmpeg  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from scipy.spatial.transform import Rotation  # noqa: E402

from sample_videos.clipgen import textures  # noqa: E402
from sample_videos.clipgen.clips import FPS, ClipTruth  # noqa: E402
from sample_videos.clipgen.world import Geom, World, paint_material, vehicle_geoms  # noqa: E402
from stages.simulate.presets import PRESETS  # noqa: E402

CV_FROM_MJ_CAM = np.diag([1.0, -1.0, -1.0])
"""MuJoCo cameras look along -z with +y up; OpenCV along +z with +y down."""
VIDEO_CRF = 22
OPTICS_BLUR_PX = 0.6
"""Gaussian sigma of the lens softness applied to every render; it also tames the aliasing of
the un-multisampled render (llvmpipe makes shadows and MSAA cost 3-5x, so both are off and
vehicles and trees carry blob shadows instead)."""


def _floats(values) -> str:
    return " ".join(f"{v:.5g}" if abs(v) < 1e4 else f"{v:.7g}" for v in np.ravel(values))


def _geom_xml(g: Geom) -> str:
    shape = f'mesh="{g.mesh}"' if g.kind == "mesh" else f'size="{_floats(g.size)}"'
    return f'<geom type="{g.kind}" {shape} pos="{_floats(g.pos)}" quat="{_floats(g.quat)}" material="{g.material}"/>'


def _asset_xml(world: World, texture_dir: Path) -> str:
    parts = ['<texture name="sky" type="skybox" builtin="gradient" rgb1="0.42 0.6 0.86" rgb2="0.86 0.9 0.95" width="512" height="512"/>']
    for name, (recipe, seed, kwargs) in world.textures.items():
        image = getattr(textures, recipe)(np.random.default_rng(seed), **kwargs)
        path = texture_dir / f"{name}.png"
        cv2.imwrite(str(path), image[..., ::-1])
        parts.append(f'<texture name="{name}" type="2d" file="{path}"/>')
    for name, m in world.materials.items():
        tex = ""
        if m.texture:
            repeat = f'texrepeat="{1 / m.tile_m:.5g} {1 / m.tile_m:.5g}" texuniform="true"' if m.tile_m else ""
            tex = f'texture="{m.texture}" {repeat}'
        parts.append(f'<material name="{name}" {tex} rgba="{_floats(m.rgba)}" specular="{m.specular}" shininess="0.3"/>')
    for name, mesh in world.meshes.items():
        parts.append(
            f'<mesh name="{name}" vertex="{_floats(mesh.vertices)}" face="{" ".join(map(str, mesh.faces.ravel()))}" '
            f'texcoord="{_floats(mesh.texcoords)}"/>'
        )
    return "\n".join(parts)


def scene_xml(clip: ClipTruth, texture_dir: Path, render_size: tuple[int, int], fovy_deg: float) -> str:
    """MJCF of the clip's world, one mocap body per other vehicle, and the dashcam."""
    world = clip.world
    rng = np.random.default_rng([clip.seed, 2])
    bodies = []
    for v in clip.vehicles[1:]:
        geoms = vehicle_geoms(world, PRESETS[v.preset], paint_material(world, rng, f"paint_{v.name}"))
        bodies.append(f'<body name="{v.name}" mocap="true">' + "".join(map(_geom_xml, geoms)) + "</body>")
    sun_azimuth = rng.uniform(0, 2 * np.pi)
    sun_elevation = np.radians(rng.uniform(35, 55))
    sun_dir = -np.array([np.cos(sun_azimuth) * np.cos(sun_elevation), np.sin(sun_azimuth) * np.cos(sun_elevation), np.sin(sun_elevation)])
    return f"""<mujoco model="{clip.name}">
<compiler angle="radian"/>
<statistic extent="100" center="0 0 0"/>
<visual>
  <global offwidth="{render_size[0]}" offheight="{render_size[1]}"/>
  <quality offsamples="0"/>
  <map znear="0.002" zfar="25" shadowclip="0.6" haze="0.15"/>
  <headlight ambient="0.38 0.38 0.38" diffuse="0.25 0.25 0.25" specular="0.05 0.05 0.05"/>
  <rgba haze="0.8 0.85 0.9 1"/>
</visual>
<default><geom contype="0" conaffinity="0"/></default>
<asset>
{_asset_xml(world, texture_dir)}
</asset>
<worldbody>
<light directional="true" castshadow="false" pos="0 0 100" dir="{_floats(sun_dir)}" diffuse="0.65 0.63 0.6" specular="0.2 0.2 0.2"/>
<geom type="plane" size="1500 1500 0.1" material="{world.ground_material}"/>
{chr(10).join(map(_geom_xml, world.geoms))}
{chr(10).join(bodies)}
<body name="dashcam" mocap="true"><camera name="dashcam" fovy="{fovy_deg:.6f}"/></body>
</worldbody>
</mujoco>"""


def _mj_quat(rotation: np.ndarray) -> np.ndarray:
    q = Rotation.from_matrix(rotation).as_quat()
    return np.array([q[3], q[0], q[1], q[2]])


class Lens:
    """The pinhole render and the warp onto the clip's (possibly distorted) image.

    Without distortion the render is the image. With distortion the pinhole image is rendered
    larger (same focal length) so every output pixel, traced back through the OpenCV model,
    lands inside it; cv2.remap then resamples it.
    """

    def __init__(self, clip: ClipTruth):
        spec = clip.camera_spec()
        self.size = (spec.width, spec.height)
        fx, fy, _, _ = spec.intrinsics()
        distortion = np.array(spec.distortion_params(), float)
        self.maps = None
        if not np.any(distortion):
            self.render_size = self.size
        else:
            u, v = np.meshgrid(np.arange(spec.width, dtype=np.float32), np.arange(spec.height, dtype=np.float32))
            pixels = np.stack([u.ravel(), v.ravel()], -1)[:, None, :]
            criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-9)
            normal = cv2.undistortPoints(pixels, spec.matrix(), distortion, None, np.eye(3), np.eye(3), criteria)[:, 0, :]
            half_w = int(np.ceil(np.abs(normal[:, 0]).max() * fx)) + 2
            half_h = int(np.ceil(np.abs(normal[:, 1]).max() * fy)) + 2
            self.render_size = (2 * half_w, 2 * half_h)
            # the render's principal point is its centre, (size - 1) / 2 in pixel-centre coordinates
            map_x = (normal[:, 0] * fx + half_w - 0.5).reshape(spec.height, spec.width)
            map_y = (normal[:, 1] * fy + half_h - 0.5).reshape(spec.height, spec.width)
            self.maps = (map_x.astype(np.float32), map_y.astype(np.float32))
        self.fovy_deg = float(np.degrees(2 * np.arctan(self.render_size[1] / 2 / fy)))

    def warp(self, image: np.ndarray) -> np.ndarray:
        if self.maps is None:
            return image
        return cv2.remap(image, *self.maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def hood_overlay(width: int, height: int, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The bonnet seen at the bottom of the frame: a mask (1 on the hood) and its dark paint
    with a soft reflection band; it bulges up in the middle, all within the last ``rows`` rows."""
    u = (np.arange(width) - width / 2) / (width / 2)
    top = height - rows + np.round(0.45 * rows * u**2).astype(int)
    v = np.arange(height)[:, None]
    mask = (v >= top[None, :]).astype(np.float32)
    mask = cv2.GaussianBlur(mask, (0, 0), 0.8)[..., None]
    depth = np.clip((v - (height - rows)) / max(rows, 1), 0, 1)
    shade = 40 + 25 * (1 - depth) + 30 * np.exp(-(((v - (height - rows * 0.7)) / (rows * 0.12)) ** 2)) * (1 - 0.6 * np.abs(u))[None, :]
    paint = np.clip(shade[..., None] * np.array([0.55, 0.6, 0.72]), 0, 255)
    return mask, paint


def render_frames(clip: ClipTruth) -> Iterator[np.ndarray]:
    """The clip's frames (RGB uint8, height x width x 3), in order."""
    lens = Lens(clip)
    with tempfile.TemporaryDirectory(prefix="clipgen_") as tmp:
        model = mujoco.MjModel.from_xml_string(scene_xml(clip, Path(tmp), lens.render_size, lens.fovy_deg))
    data = mujoco.MjData(model)
    renderer = mujoco.Renderer(model, height=lens.render_size[1], width=lens.render_size[0])
    mocap = {v.name: model.body_mocapid[model.body(v.name).id] for v in clip.vehicles[1:]}
    cam_mocap = model.body_mocapid[model.body("dashcam").id]
    rows = clip.camera["hood_mask_rows"]
    hood = hood_overlay(*lens.size, rows) if rows else None
    times = clip.frame_times_s
    cam_poses = clip.world_from_cam(times)
    try:
        for k, t in enumerate(times):
            for v in clip.vehicles[1:]:
                x, y, yaw = v.track.at(t)
                data.mocap_pos[mocap[v.name]] = (x, y, 0.0)
                data.mocap_quat[mocap[v.name]] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
            data.mocap_pos[cam_mocap] = cam_poses[k, :3, 3]
            data.mocap_quat[cam_mocap] = _mj_quat(cam_poses[k, :3, :3] @ CV_FROM_MJ_CAM)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera="dashcam")
            frame = cv2.GaussianBlur(lens.warp(renderer.render()), (0, 0), OPTICS_BLUR_PX)
            if hood is not None:
                frame = (frame * (1 - hood[0]) + hood[1] * hood[0]).astype(np.uint8)
            yield frame
    finally:
        renderer.close()


def write_video(path: Path, frames: Iterator[np.ndarray], size: tuple[int, int], creation_utc: str) -> int:
    """H.264 (yuv420p, constant 30 fps) mp4; returns the number of frames written."""
    writer = imageio_ffmpeg.write_frames(
        str(path),
        size,
        fps=FPS,
        codec="libx264",
        quality=None,
        macro_block_size=8,
        ffmpeg_log_level="error",
        output_params=["-crf", str(VIDEO_CRF), "-preset", "medium", "-movflags", "+faststart", "-metadata", f"creation_time={creation_utc}"],
    )
    writer.send(None)
    count = 0
    for frame in frames:
        writer.send(np.ascontiguousarray(frame))
        count += 1
    writer.close()
    return count
