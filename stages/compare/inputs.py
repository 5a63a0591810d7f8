"""What a run has to compare, read from its artifacts: the frames' times, the camera, the GPS
fixes, the fused trajectory, every simulated vehicle and its box; absent pieces are None or empty
(a run without video has no frames, a stage that wrote no file a warning said by the stage)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from stages import geometry
from stages.artifacts import (CameraRecord, KeyframePoses, Run, Table, read_camera, read_frame_times, read_gps_table,
                              read_keyframe_poses)
from stages.geodesy import EnuFrame
from stages.sfm_points import SfmPoints, placed_in_world, read_sfm_points
from stages.simulate.bumpers import PART_NAMES
from stages.simulate.presets import VehiclePreset, vehicle_preset
from stages.trajectory import Trajectory, read_trajectory


@dataclass(frozen=True)
class SimVehicle:
    """One vehicle of ``simulate/trajectories.csv``: its reference point (rear axle centre on the
    ground), yaw, speed, steering and drive torque on the simulation's control clock."""

    name: str
    preset: VehiclePreset
    t_s: np.ndarray
    xyz: np.ndarray
    yaw: np.ndarray
    """Unwrapped (continuous through +-pi), so that it interpolates."""
    speed: np.ndarray
    steer: np.ndarray
    torque: np.ndarray
    target: Trajectory | None
    """What it was asked to follow (the scene's trajectory file); the ego's is the fused one."""
    bumper_crush_m: np.ndarray
    """(T, 6): each bumper part's crush at the vehicle's times (simulate/bumpers.csv; 0 if unlisted)."""
    bumper_turn_rad: np.ndarray

    def world_from_vehicle(self, t_s: np.ndarray) -> np.ndarray:
        """Poses at ``t_s`` (NaN outside the simulated span: a vehicle is not extrapolated)."""
        xyz = np.column_stack([np.interp(t_s, self.t_s, c, left=np.nan, right=np.nan) for c in self.xyz.T])
        yaw = np.interp(t_s, self.t_s, self.yaw, left=np.nan, right=np.nan)
        return geometry.pose(geometry.rotation_z(yaw), xyz)

    def box_corners(self) -> np.ndarray:
        """(8, 3) corners of the preset's body box in the vehicle frame: bottom face, then top."""
        p = self.preset
        x = (-p.rear_overhang_m, p.wheelbase_m + p.front_overhang_m)
        y = (-p.width_m / 2, p.width_m / 2)
        face = [(x[0], y[0]), (x[1], y[0]), (x[1], y[1]), (x[0], y[1])]
        return np.array([(a, b, z) for z in (0.0, p.height_m) for a, b in face])


@dataclass(frozen=True)
class Fused:
    t_s: np.ndarray
    world_from_vehicle: np.ndarray
    speed: np.ndarray
    sigma_xy: np.ndarray


@dataclass(frozen=True)
class Inputs:
    frame_t_s: np.ndarray
    """Every video frame's time; empty without video."""
    video: Path | None
    camera: CameraRecord
    enu: EnuFrame
    gps: Table
    fused: Fused
    vehicles: tuple[SimVehicle, ...]
    ego: str
    stats: dict[str, dict]
    """Each earlier stage's stats.json that exists (track and sfm do not without video)."""
    collisions: list[dict]
    """simulate/collisions.json (empty without one)."""
    keyframes: KeyframePoses | None
    """sfm/poses.csv (None without SfM)."""
    sfm_points: dict[int, SfmPoints]
    """Each SfM model's points, in its own frame and units."""

    @property
    def has_video(self) -> bool:
        return self.video is not None and len(self.frame_t_s) > 0 and self.camera.width > 0

    def world_from_cam(self, t_s: np.ndarray) -> np.ndarray:
        """The estimated camera pose: the fused vehicle pose times the camera mount."""
        poses = geometry.interpolate_poses(self.fused.t_s, self.fused.world_from_vehicle, t_s)
        return poses @ self.camera.vehicle_from_cam

    def matrix(self) -> np.ndarray:
        c = self.camera
        return np.array([[c.fx, 0, c.cx], [0, c.fy, c.cy], [0, 0, 1.0]])

    def distortion(self) -> np.ndarray:
        """OpenCV's (k1, k2, p1, p2): every COLMAP model here lists its parameters in that order."""
        d = np.asarray(self.camera.distortion, float)
        return np.pad(d, (0, 4 - len(d)))


def _fused(run: Run) -> Fused:
    table = run.read_table("fuse", "trajectory.csv")
    angles = np.column_stack([table["yaw"], table["pitch"], table["roll"]])
    rotation = Rotation.from_euler("ZYX", angles).as_matrix()
    poses = geometry.pose(rotation, np.column_stack([table["x"], table["y"], table["z"]]))
    return Fused(table["t_s"], poses, table["speed"], table["sigma_xy"])


def _bumpers(parts: Table | None, name: str, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 6) crush and turn of vehicle ``name``'s bumper parts at its times ``t_s``, from
    simulate/bumpers.csv (which lists only the parts that moved)."""
    crush, turn = np.zeros((len(t_s), len(PART_NAMES))), np.zeros((len(t_s), len(PART_NAMES)))
    for i, part in enumerate(PART_NAMES if parts is not None and len(parts["t_s"]) else ()):
        rows = (parts["vehicle"] == name) & (parts["part"] == part)
        if rows.any():
            crush[:, i] = np.interp(t_s, parts["t_s"][rows], parts["crush_m"][rows])
            turn[:, i] = np.interp(t_s, parts["t_s"][rows], parts["turn_rad"][rows])
    return crush, turn


def _vehicles(run: Run, enu: EnuFrame) -> tuple[tuple[SimVehicle, ...], str]:
    scene = run.scene()
    specs = {scene.ego.name: scene.ego, **{v.name: v for v in scene.vehicles}}
    table = run.read_table("simulate", "trajectories.csv")
    parts = run.read_table("simulate", "bumpers.csv") if run.has("simulate", "bumpers.csv") else None
    vehicles = []
    for name in dict.fromkeys(table["vehicle"]):  # in the file's order
        rows = table["vehicle"] == name
        spec = specs.get(name)
        preset = vehicle_preset(spec.preset if spec else "sedan", spec.overrides if spec else None, run.root / Run.SCENE, name)
        target = read_trajectory(spec.trajectory, enu) if spec is not None and spec.trajectory is not None and name != scene.ego.name else None
        col = {k: table[k][rows] for k in ("t_s", "x", "y", "z", "yaw", "speed", "steer", "torque")}
        vehicles.append(SimVehicle(name, preset, col["t_s"], np.column_stack([col["x"], col["y"], col["z"]]), np.unwrap(col["yaw"]),
                                   col["speed"], col["steer"], col["torque"], target, *_bumpers(parts, name, col["t_s"])))  # fmt: skip
    return tuple(vehicles), scene.ego.name


def read_inputs(run: Run) -> Inputs:
    origin = run.read_json("ingest", "origin.json")
    enu = EnuFrame(origin["lat"], origin["lon"], origin.get("alt", 0.0))
    vehicles, ego = _vehicles(run, enu)
    keyframes = read_keyframe_poses(run) if run.has("sfm", "poses.csv") else None
    stats = {s: run.read_json(s, "stats.json") for s in ("ingest", "track", "sfm", "fuse", "simulate") if run.has(s, "stats.json")}
    return Inputs(
        frame_t_s=read_frame_times(run), video=run.scene().video, camera=read_camera(run), enu=enu,
        gps=read_gps_table(run), fused=_fused(run), vehicles=vehicles, ego=ego, stats=stats,
        collisions=run.read_json("simulate", "collisions.json") if run.has("simulate", "collisions.json") else [],
        keyframes=keyframes, sfm_points={int(m): read_sfm_points(run, int(m)) for m in np.unique(keyframes.model)} if keyframes else {},
    )  # fmt: skip


def tracking_error(vehicle: SimVehicle, fused: Fused, ego: str) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal distance (m) of the simulated vehicle from what it followed, at the target's
    own times within the simulated span: the fused trajectory for the ego, the scene's file for
    the others (no target: empty)."""
    if vehicle.name == ego:
        t_s, xy = fused.t_s, fused.world_from_vehicle[:, :2, 3]
    elif vehicle.target is not None:
        t_s, xy = vehicle.target.t_s, np.column_stack([vehicle.target.x, vehicle.target.y])
    else:
        return np.empty(0), np.empty(0)
    inside = (t_s >= vehicle.t_s[0]) & (t_s <= vehicle.t_s[-1])
    sim = np.column_stack([np.interp(t_s[inside], vehicle.t_s, vehicle.xyz[:, i]) for i in (0, 1)])
    return t_s[inside], np.linalg.norm(sim - xy[inside], axis=1)


def sfm_points_in_world(inputs: Inputs) -> tuple[np.ndarray, np.ndarray]:
    """Every SfM point (ENU metres, colours) placed through the estimated camera poses
    (:func:`stages.sfm_points.placed_in_world`)."""
    xyz, rgb = [np.zeros((0, 3))], [np.zeros((0, 3), np.uint8)]
    for model, points in inputs.sfm_points.items():
        keys = inputs.keyframes.of_model(model)
        world, rows, _ = placed_in_world(points, geometry.invert(keys.cam_from_world), inputs.world_from_cam(keys.t_s))
        xyz.append(world)
        rgb.append(points.rgb[rows])
    return np.concatenate(xyz), np.concatenate(rgb)
