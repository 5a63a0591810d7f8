"""The simulated dashcam view: ``simulate/scene.xml`` with every vehicle placed where the
simulation had it, rendered from the estimated camera pose through the camera's lens."""
from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from stages.compare.inputs import Inputs
from stages.render import DashcamRenderer, Lens, with_dashcam

NEAR_M, FAR_M = 0.1, 2000.0
"""Clip planes of the view. MuJoCo's are fractions of the model's extent, which a scene's height
field makes hundreds of metres: its default near plane (1 %) cut the road off 3 m ahead."""


def _for_display(spec: mujoco.MjSpec) -> mujoco.MjSpec:
    """The simulation's model dressed to be looked at, not changed: a sky instead of black, no
    shadows or multisampling (on a software renderer they cost 8x: 85 -> 10 ms a frame), and a
    coarser ground mesh."""
    spec.add_texture(name="compare_sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.42, 0.6, 0.86], rgb2=[0.86, 0.9, 0.95], width=512, height=512)  # fmt: skip
    for light in spec.lights:
        light.castshadow = False
    spec.visual.quality.offsamples = 0
    _coarse_ground(spec)
    return spec


DISPLAY_GROUND_TOLERANCE_M = 0.02
"""How far the displayed ground may depart from the simulated one: below what the 640x360 view
resolves at 5 m (a pixel there is ~1 cm)."""
DISPLAY_GROUND_STRIDES = (8, 6, 4, 3, 2)
"""Coarsenings tried for display, coarsest first."""


def _resampled(heights_m: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The grid ``heights_m`` resampled (bilinear, same extent) to ``shape``."""
    grid = RegularGridInterpolator(tuple(np.linspace(0, 1, n) for n in heights_m.shape), heights_m)
    rows, cols = (np.linspace(0, 1, n) for n in shape)
    return grid(np.stack(np.meshgrid(rows, cols, indexing="ij"), axis=-1))


def _coarse_ground(spec: mujoco.MjSpec) -> None:
    """Each height field thinned to the coarsest grid that stays within
    DISPLAY_GROUND_TOLERANCE_M of the simulated one: on a software renderer its triangles are
    most of a frame (intersection's 324x356 grid: 35 of 39 ms; every 4th sample: 11 ms)."""
    for field in spec.hfields:
        # MuJoCo normalises the elevations to [0, 1] over size[2] metres
        raw = np.asarray(field.userdata, float).reshape(field.nrow, field.ncol)
        heights_m = (raw - raw.min()) / max(np.ptp(raw), 1e-12) * field.size[2]
        for stride in DISPLAY_GROUND_STRIDES:
            shape = tuple(max(2, -(-(n - 1) // stride) + 1) for n in heights_m.shape)
            coarse = _resampled(heights_m, shape)
            if np.abs(_resampled(coarse, heights_m.shape) - heights_m).max() <= DISPLAY_GROUND_TOLERANCE_M:
                break
        else:
            continue
        field.nrow, field.ncol, field.userdata = *shape, coarse.ravel().tolist()
        field.size = [*field.size[:2], max(np.ptp(coarse), 1e-6), field.size[3]]
        for geom in spec.geoms:
            if geom.type == mujoco.mjtGeom.mjGEOM_HFIELD and geom.hfieldname == field.name:
                geom.pos = [*geom.pos[:2], geom.pos[2] + coarse.min()]


HIDDEN_GROUP = 3
"""A geom group MuJoCo's renderer does not draw by default."""


def _hide_vehicle(model: mujoco.MjModel, name: str) -> None:
    """Every geom of vehicle ``name``'s body tree moved to HIDDEN_GROUP."""
    chassis = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{name}/chassis")
    if chassis >= 0:
        model.geom_group[model.body_rootid[model.geom_bodyid] == model.body_rootid[chassis]] = HIDDEN_GROUP


class SimulatedView:
    def __init__(self, scene_xml: Path, inputs: Inputs):
        camera = inputs.camera
        lens = Lens(camera.width, camera.height, inputs.matrix(), inputs.distortion())
        self.model = with_dashcam(_for_display(mujoco.MjSpec.from_file(str(scene_xml))), lens).compile()
        self.model.vis.map.znear, self.model.vis.map.zfar = NEAR_M / self.model.stat.extent, FAR_M / self.model.stat.extent
        _hide_vehicle(self.model, inputs.ego)  # the dashcam's own car: its box shell is no bonnet
        self.data = mujoco.MjData(self.model)
        self.renderer = DashcamRenderer(self.model, lens)
        self.inputs = inputs
        # each vehicle's chassis hangs from a free joint '<name>/root' (simulate's MJCF builder)
        joints = {v.name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"{v.name}/root") for v in inputs.vehicles}
        self.qpos_at = {name: self.model.jnt_qposadr[j] for name, j in joints.items() if j >= 0}

    def render(self, t_s: float, world_from_cam: np.ndarray) -> np.ndarray:
        """RGB frame at video time ``t_s``; a vehicle outside its simulated span stays where it was."""
        for vehicle in self.inputs.vehicles:
            if vehicle.name not in self.qpos_at:
                continue
            pose = vehicle.world_from_vehicle(np.array([t_s]))[0]
            if np.isfinite(pose).all():
                a = self.qpos_at[vehicle.name]
                yaw = np.arctan2(pose[1, 0], pose[0, 0])
                self.data.qpos[a : a + 7] = (*pose[:3, 3], np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
        return self.renderer.render(self.data, world_from_cam)

    def close(self) -> None:
        self.renderer.close()
