"""What fuse reads from the run folder: frames, GPS fixes, the rig (camera mount and antenna),
optional KLT flow and optional SfM models, checked and put into SI arrays."""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from stages import geometry
from stages.artifacts import Run, read_camera, read_frame_times, read_gps_table, read_keyframe_poses
from stages.columns import Columns
from stages.errors import InputError
from stages.sfm_points import SfmPoints, read_sfm_points


@dataclass(frozen=True)
class Gps(Columns):
    """GPS fixes on video time: antenna ENU position, HDOP, Doppler ground speed and course
    (NaN where the log has none)."""

    t_s: np.ndarray
    enu_m: np.ndarray
    hdop: np.ndarray
    speed_m_s: np.ndarray
    course_yaw_rad: np.ndarray
    """Direction of the antenna's ground velocity as a yaw (counter-clockwise from east)."""

    def shifted(self, offset_s: float) -> "Gps":
        return replace(self, t_s=self.t_s + offset_s)

    @property
    def period_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))


@dataclass(frozen=True)
class Rig:
    """Where the camera and the GPS antenna sit on the vehicle (reference point: rear axle, ground)."""

    vehicle_from_cam: np.ndarray
    antenna_m: np.ndarray
    """Antenna in the vehicle frame; the camera's optical centre when the camera file gives none
    (a dashcam's own receiver)."""

    @property
    def camera_height_m(self) -> float:
        """Height of the optical centre above the road under the vehicle."""
        return float(self.vehicle_from_cam[2, 3])


@dataclass(frozen=True)
class SfmModel:
    """One connected SfM model: keyframe poses in its own arbitrary-scale frame, and its points."""

    model_id: int
    t_s: np.ndarray
    world_from_cam: np.ndarray
    """(k, 4, 4) camera poses (OpenCV axes) in model units."""
    points: SfmPoints
    """Its reconstructed 3-D points in model units (for the road plane and survey anchoring)."""

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


@dataclass(frozen=True)
class FuseInputs:
    frame_t_s: np.ndarray
    gps: Gps
    rig: Rig
    time_sync: str
    """ingest's time_sync: 'assumed' means the GPS clock offset is unknown."""
    flow: dict | None
    """track/flow.csv columns (t_s, median_flow_px), when the track stage wrote it."""
    models: list[SfmModel]


def read_gps(run: Run) -> Gps:
    table = read_gps_table(run)
    path = run.path("ingest", "gps.csv")
    enu = np.column_stack([table["e"], table["n"], table["u"]])
    good = np.isfinite(enu).all(axis=1) & np.isfinite(table["t_s"]) & (np.nan_to_num(table["fix"], nan=1) > 0)
    if good.sum() < 2:
        raise InputError(path, f"only {good.sum()} usable GPS fix(es); need at least two")
    hdop = table["hdop"][good]
    # a log without HDOP (some GPX/CSV) gets the median of the others, or 1 (equal weights)
    hdop = np.where(np.isfinite(hdop) & (hdop > 0), hdop, np.nanmedian(hdop) if np.isfinite(hdop).any() else 1.0)
    order = np.argsort(table["t_s"][good], kind="stable")
    course_yaw = np.radians(90.0 - table["course"][good])  # degrees from north, clockwise -> yaw
    return Gps(table["t_s"][good][order], enu[good][order], hdop[order], table["speed"][good][order], course_yaw[order])


def read_rig(run: Run) -> Rig:
    camera = read_camera(run)
    antenna = camera.gps_antenna_m
    return Rig(camera.vehicle_from_cam, camera.vehicle_from_cam[:3, 3].copy() if antenna is None else antenna)


def read_flow(run: Run) -> dict | None:
    if not run.has("track", "flow.csv"):
        return None
    table = run.read_table("track", "flow.csv")
    return {"t_s": table["t_s"], "median_flow_px": table["median_flow_px"]}


def read_models(run: Run) -> list[SfmModel]:
    """The SfM models of ``sfm/poses.csv`` (cam_from_world per keyframe), largest first."""
    if not run.has("sfm", "poses.csv"):
        return []
    poses = read_keyframe_poses(run)
    world_from_cam = geometry.invert(poses.cam_from_world)
    models = []
    for model_id in np.unique(poses.model):
        rows = np.flatnonzero(poses.model == model_id)
        rows = rows[np.argsort(poses.t_s[rows], kind="stable")]
        if len(rows) >= 2:
            models.append(SfmModel(int(model_id), poses.t_s[rows], world_from_cam[rows], read_sfm_points(run, int(model_id))))
    return sorted(models, key=lambda m: -len(m.t_s))


def read_inputs(run: Run) -> FuseInputs:
    frames = read_frame_times(run)
    stats = run.read_json("ingest", "stats.json") if run.has("ingest", "stats.json") else {}
    return FuseInputs(
        frame_t_s=frames,
        gps=read_gps(run),
        rig=read_rig(run),
        time_sync=stats.get("time_sync", "assumed"),
        flow=read_flow(run),
        models=read_models(run),
    )
