"""Ingest: the frame table, GPS fixes on video time in local ENU, and the camera (paper sec. 6.2).

Reads the scene's video, GPS log and camera file; writes ``ingest/frames.csv``, ``ingest/gps.csv``,
``ingest/origin.json`` and ``ingest/camera.json``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import NonNegativeFloat, TypeAdapter

from stages.artifacts import Run, write_camera, write_frame_times, write_gps_table
from stages.camera import CameraSpec, Mount
from stages.config import Fraction, load_yaml, stage_config, validate_record
from stages.errors import InputError
from stages.geodesy import EnuFrame
from stages.gps import GpsFaults, GpsLog, read_gps
from stages.scene import Scene
from stages.video import VideoInfo, read_video_info

STAGE = "ingest"
UNCALIBRATED_HFOV_DEG = 70.0
"""Field-of-view guess for a clip without a camera file: typical of dashcams (60-90 deg)."""


@stage_config
class IngestConfig:
    gps_format: Literal["auto", "nmea", "gpx", "csv"] = "auto"
    """GPS log format; ``auto`` chooses by the file's suffix."""
    gps_margin_s: NonNegativeFloat = 5.0
    """Fixes up to this long before the first and after the last frame are kept, so smoothing
    has support at the clip's ends; fixes further out are dropped (counted)."""
    max_missing_frame_share: Fraction = 0.05
    """A video decoding fewer frames than its container declares is an error beyond this share
    of them (a truncated or damaged file); below it the shortfall is a warning in stats.json."""


@dataclass
class IngestResult:
    frames: int
    frames_declared: int
    """Frames the container says it holds (0: it does not say)."""
    frames_missing: int
    """Declared frames that did not decode."""
    duration_s: float
    nominal_fps: float
    width: int
    height: int
    gps_format: str
    gps_records: int
    gps_fixes: int
    """Fixes written to gps.csv."""
    gps_rate_hz: float
    gps_outside_video: int
    """Fixes dropped for lying more than ``gps_margin_s`` outside the video."""
    gps_faults: GpsFaults
    time_sync: str
    """How GPS time was put on video time: video_start_utc, time_offset_s or assumed (offset 0)."""
    gps_start_t_s: float
    """Video time of the GPS log's first fix."""
    origin_source: str
    camera_calibrated: bool
    warnings: list[str]
    """Input problems survived, one line each (e.g. frames missing from the video)."""


def missing_frames(path: Path, video: VideoInfo, max_share: float) -> tuple[int, list[str]]:
    """Declared frames that did not decode, and a warning about them; an error beyond ``max_share``."""
    missing = max(video.frames_declared - len(video.t_s), 0)
    if not missing:
        return 0, []
    shortfall = f"{len(video.t_s)} of the {video.frames_declared} frames its container declares decode"
    if missing > max_share * video.frames_declared:
        limit = f"ingest.max_missing_frame_share = {max_share:g}"
        raise InputError(path, f"only {shortfall} (truncated or damaged?); more missing than {limit}")
    return missing, [f"{path.name}: only {shortfall}"]


def load_camera(path: Path | None, video: VideoInfo | None) -> CameraSpec | None:
    """The camera file, checked against the video; a field-of-view guess when there is none;
    None for a GPS-only scene (neither camera file nor video)."""
    if path is None:
        if video is None:
            return None
        return CameraSpec(width=video.width, height=video.height, model="PINHOLE", hfov_deg=UNCALIBRATED_HFOV_DEG)
    camera = validate_record(path, TypeAdapter(CameraSpec), load_yaml(path))
    if video is not None and (camera.width, camera.height) != (video.width, video.height):
        raise InputError(
            path, f"camera resolution {camera.width}x{camera.height} disagrees with the video's {video.width}x{video.height}"
        )
    return camera


TIME_RESOLUTION_S = 1e-6
"""GPS times are rounded to this: POSIX seconds in float64 carry ~0.2 us of rounding noise."""


def gps_video_times(log: GpsLog, scene: Scene) -> tuple[np.ndarray, str]:
    """Map GPS UTC onto video time (seconds from the first frame) as the scene says."""
    t_s, how = _gps_video_times(log.fixes.utc_s, scene)
    return np.round(t_s / TIME_RESOLUTION_S) * TIME_RESOLUTION_S, how


def _gps_video_times(utc_s: np.ndarray, scene: Scene) -> tuple[np.ndarray, str]:
    if scene.video_start_utc is not None:
        return utc_s - scene.video_start_utc.timestamp(), "video_start_utc"
    if scene.time_offset_s is not None:
        return utc_s - utc_s[0] + scene.time_offset_s, "time_offset_s"
    return utc_s - utc_s[0], "assumed"


def select_video_span(
    gps_path: Path, t_s: np.ndarray, duration_s: float | None, margin_s: float
) -> np.ndarray:
    """Indices of fixes within the video span plus margin; errors if they do not overlap the video."""
    if duration_s is None:
        return np.arange(len(t_s))
    inside = (t_s >= 0) & (t_s <= duration_s)
    if not inside.any():
        raise InputError(
            gps_path,
            f"GPS spans {t_s[0]:.1f}..{t_s[-1]:.1f} s of video time, which does not overlap the video "
            f"(0..{duration_s:.1f} s); check video_start_utc / time_offset_s",
        )
    keep = np.flatnonzero((t_s >= -margin_s) & (t_s <= duration_s + margin_s))
    if len(keep) < 2:
        raise InputError(gps_path, f"only {len(keep)} GPS fix(es) overlap the video; need at least two")
    return keep


def gps_rate_hz(t_s: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(t_s)))


def camera_record(camera: CameraSpec | None) -> dict:
    """camera.json: the camera file resolved (intrinsics, distortion, vehicle_from_cam). Without a
    camera (GPS only) just the default mount, whose antenna lever arm is then zero horizontally."""
    if camera is None:
        return {"calibrated": False, "vehicle_from_cam": Mount().vehicle_from_cam(), "gps_antenna_m": None}
    fx, fy, cx, cy = camera.intrinsics()
    return {
        **asdict(camera), "fx": fx, "fy": fy, "cx": cx, "cy": cy, "distortion": camera.distortion_params(),
        "calibrated": camera.calibrated, "vehicle_from_cam": camera.mount.vehicle_from_cam(),
    }  # fmt: skip


def run(run: Run, cfg: IngestConfig) -> IngestResult:
    scene = run.scene()
    if scene.gps is None:
        raise InputError(run.root / Run.SCENE, "the scene gives no 'gps' file")
    video = read_video_info(scene.video, lambda it, n: run.progress(it, n, "ingest: frames")) if scene.video else None
    frames_missing, warnings = missing_frames(scene.video, video, cfg.max_missing_frame_share) if video else (0, [])
    camera = load_camera(scene.camera, video)
    log = read_gps(scene.gps, cfg.gps_format)
    t_all, time_sync = gps_video_times(log, scene)
    keep = select_video_span(scene.gps, t_all, video.t_s[-1] if video else None, cfg.gps_margin_s)
    fixes, t_s = log.fixes.take(keep), t_all[keep]

    origin = scene.origin or EnuFrame(float(fixes.lat[0]), float(fixes.lon[0]), float(np.nan_to_num(fixes.alt[0])))
    frame = EnuFrame(origin.lat, origin.lon, origin.alt)
    alt = np.where(np.isnan(fixes.alt), frame.alt, fixes.alt)
    e, n, u = frame.to_enu(fixes.lat, fixes.lon, alt)

    frames_t = video.t_s if video else np.zeros(0)
    write_frame_times(run, frames_t)
    write_gps_table(
        run,
        {
            "t_s": t_s, "lat": fixes.lat, "lon": fixes.lon, "alt": fixes.alt, "e": e, "n": n, "u": u,
            "hdop": fixes.hdop, "fix": fixes.fix.astype(int), "speed": fixes.speed, "course": fixes.course,
        },
    )  # fmt: skip
    run.write_json(STAGE, "origin.json", {"lat": frame.lat, "lon": frame.lon, "alt": frame.alt, "source": "scene" if scene.origin else "first_fix"})
    write_camera(run, camera_record(camera))
    return IngestResult(
        frames=len(frames_t),
        frames_declared=video.frames_declared if video else 0,
        frames_missing=frames_missing,
        duration_s=float(frames_t[-1]) if video else 0.0,
        nominal_fps=video.nominal_fps if video else 0.0,
        width=camera.width if camera else 0,
        height=camera.height if camera else 0,
        gps_format=log.format,
        gps_records=log.records,
        gps_fixes=len(keep),
        gps_rate_hz=gps_rate_hz(t_s),
        gps_outside_video=len(t_all) - len(keep),
        gps_faults=log.faults,
        time_sync=time_sync,
        gps_start_t_s=float(t_all[0]),
        origin_source="scene" if scene.origin else "first_fix",
        camera_calibrated=bool(camera and camera.calibrated),
        warnings=warnings,
    )
