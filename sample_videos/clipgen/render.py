"""Rendering a clip: the world and vehicles as MJCF, MuJoCo offscreen frames from the ego
camera (through :mod:`stages.render`'s lens), and the hood."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Iterator

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from sample_videos.clipgen import textures  # noqa: E402
from sample_videos.clipgen.clips import ClipTruth  # noqa: E402
from sample_videos.clipgen.world import Geom, World, paint_material, vehicle_geoms  # noqa: E402
from stages.render import DashcamRenderer, Lens  # noqa: E402
from stages.simulate.presets import PRESETS  # noqa: E402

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
    spec = clip.camera_spec()
    lens = Lens(spec.width, spec.height, spec.matrix(), spec.distortion_params())
    with tempfile.TemporaryDirectory(prefix="clipgen_") as tmp:
        model = mujoco.MjModel.from_xml_string(scene_xml(clip, Path(tmp), lens.render_size, lens.fovy_deg))
    data = mujoco.MjData(model)
    renderer = DashcamRenderer(model, lens)
    mocap = {v.name: model.body_mocapid[model.body(v.name).id] for v in clip.vehicles[1:]}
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
            frame = cv2.GaussianBlur(renderer.render(data, cam_poses[k]), (0, 0), OPTICS_BLUR_PX)
            if hood is not None:
                frame = (frame * (1 - hood[0]) + hood[1] * hood[0]).astype(np.uint8)
            yield frame
    finally:
        renderer.close()
