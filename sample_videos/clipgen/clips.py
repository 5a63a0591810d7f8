"""The sample clips: each scripted as roads, vehicles with paths and speed profiles, a crash,
a camera and a GPS receiver. ``build_clip`` computes every ground truth without rendering."""
from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Callable

import numpy as np
from scipy.spatial.transform import Rotation

from sample_videos.clipgen.crash import Crash, collide
from sample_videos.clipgen.geometry import LaneChange, centreline, lane, straight, turn
from sample_videos.clipgen.gps import GpsFixes, GpsReceiver, simulate_fixes
from sample_videos.clipgen.layouts import LANE_M, Crossroads, rural_world, urban_world
from sample_videos.clipgen.motion import (
    EMERGENCY_JERK_M_S3,
    Ramp,
    Track,
    align_start,
    distance_m,
    drive,
    realism_violations,
    time_grid,
)
from sample_videos.clipgen.world import World
from stages.camera import CameraSpec
from stages.geodesy import EnuFrame
from stages.simulate.presets import PRESETS

FPS = 30
WIDTH, HEIGHT = 640, 360
LEAD_IN_S = 3.0
"""Trajectories start this long before the first frame (the GPS log starts before the video)."""
TAIL_S = 3.0
AFTER_CRASH_S = 1.0
"""A crash clip ends about this long after first contact."""
MAX_CLIP_S = 20.0


@dataclass(frozen=True)
class Vehicle:
    name: str
    preset: str
    track: Track


@dataclass(frozen=True)
class ClipTruth:
    """Everything a clip is made of, except the rendered pixels."""

    name: str
    seed: int
    duration_s: float
    video_start_utc: datetime
    origin: EnuFrame
    camera: dict
    """camera.yaml content (validates as stages.camera.CameraSpec)."""
    vehicles: tuple[Vehicle, ...]
    """The ego first, then the others as named in scene.yaml."""
    crash: Crash | None
    receiver: GpsReceiver
    fixes: GpsFixes
    gps_formats: tuple[str, ...]
    """Extra GPS files beside gps.nmea: 'gpx' and/or 'csv'."""
    world: World
    description: str

    @property
    def n_frames(self) -> int:
        return int(round(self.duration_s * FPS))

    @property
    def frame_times_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / FPS

    @property
    def ego(self) -> Vehicle:
        return self.vehicles[0]

    def camera_spec(self) -> CameraSpec:
        return CameraSpec(**self.camera)

    def world_from_cam(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 4, 4) ego camera poses (OpenCV axes): world_from_vehicle @ vehicle_from_cam."""
        x, y, yaw = self.ego.track.at(t_s)
        world_from_vehicle = np.tile(np.eye(4), (len(t_s), 1, 1))
        world_from_vehicle[:, :3, :3] = Rotation.from_euler("z", yaw[:, None]).as_matrix()
        world_from_vehicle[:, 0, 3], world_from_vehicle[:, 1, 3] = x, y
        return world_from_vehicle @ self.camera_spec().mount.vehicle_from_cam()


def camera_file(hfov_deg, position_m, rpy_deg, antenna_m, distortion=(0.0, 0.0, 0.0, 0.0), hood_rows=0) -> dict:
    """camera.yaml content for a pinhole (plus OpenCV distortion) camera of the given field of view."""
    fx = round(WIDTH / 2 / np.tan(np.radians(hfov_deg) / 2), 3)
    return {
        "model": "OPENCV",
        "width": WIDTH,
        "height": HEIGHT,
        "fx": fx,
        "fy": fx,
        "cx": (WIDTH - 1) / 2,  # the exact centre in OpenCV's pixel-centre coordinates
        "cy": (HEIGHT - 1) / 2,
        "distortion": list(distortion),
        "mount": {"position_m": list(position_m), "rpy_deg": list(rpy_deg)},
        "gps_antenna_m": list(antenna_m),
        "hood_mask_rows": hood_rows,
    }


def crash_duration_s(crash: Crash) -> float:
    """Clip length: whole frames up to about AFTER_CRASH_S past first contact."""
    duration = np.floor((crash.first_contact_t_s + AFTER_CRASH_S) * FPS) / FPS
    if duration > MAX_CLIP_S:
        raise ValueError(f"crash at {crash.first_contact_t_s:.2f} s makes the clip longer than {MAX_CLIP_S} s")
    return float(duration)


def finish(name: str, seed: int, vehicles: list[Vehicle], crash_pair: tuple[str, str], **clip) -> ClipTruth:
    """Resolve the scripted crash, check realism, simulate the GPS and assemble the clip."""
    tracks = {v.name: v for v in vehicles}
    a, b = crash_pair
    crash, track_a, track_b = collide((a, b), (tracks[a].track, tracks[b].track), (PRESETS[tracks[a].preset], PRESETS[tracks[b].preset]))
    tracks[a] = Vehicle(a, tracks[a].preset, track_a)
    tracks[b] = Vehicle(b, tracks[b].preset, track_b)
    for v in tracks.values():
        broken = realism_violations(v.track, crash.first_contact_t_s)
        if broken:
            raise ValueError(f"{name}: {v.name} breaks the realism bounds: {', '.join(broken)}")
    duration = crash_duration_s(crash)
    ego = tracks["ego"]
    fixes = simulate_fixes(
        np.random.default_rng([seed, 1]), ego.track, tuple(clip["camera"]["gps_antenna_m"]), clip["video_start_utc"], duration, clip["origin"], clip["receiver"]
    )
    return ClipTruth(name=name, seed=seed, duration_s=duration, vehicles=tuple(tracks.values()), crash=crash, fixes=fixes, **clip)


# ------------------------------------------------------------------------------------ intersection


def intersection(seed: int) -> ClipTruth:
    """Munich: the ego drives north, eases off approaching a junction and carries on through on
    green; an SUV running the red from the right strikes the ego's right side (a T-bone)."""
    rng = np.random.default_rng([seed, 0])
    t = time_grid(-LEAD_IN_S, MAX_CLIP_S + TAIL_S)
    hit_s = 11.6
    sedan, suv = PRESETS["sedan"], PRESETS["suv"]
    ego_u, ego_ramps = -8.0, [Ramp(2.5, 7.5, 1.6), Ramp(7.0, 9.5, 1.0)]
    u_lo = -250.0
    body_u = ego_u + distance_m(t, 12.5, ego_ramps, hit_s) + sedan.body_centre_x_m
    road = Crossroads((0.0, -30.0), np.pi / 2, body_u - LANE_M / 2, (u_lo, body_u + 260.0), (-260.0, 200.0))
    main, cross = road.main_centre(), road.cross_centre()
    north, south = lane(main, -LANE_M / 2), lane(main.reversed(), -LANE_M / 2)
    west, east = lane(cross, -LANE_M / 2), lane(cross.reversed(), -LANE_M / 2)

    def along_north(u: float) -> float:
        return u - u_lo

    def along_south(u: float) -> float:
        return south.length_m - along_north(u)

    ego = drive(north, t, along_north(ego_u), 12.5, ego_ramps)
    crossing_ramps = [Ramp(hit_s - 0.4, 0.0, 8.0, EMERGENCY_JERK_M_S3)]
    right_side_v = -LANE_M / 2 - sedan.width_m / 2
    front_along = right_side_v - road.cross_v_range_m[0]
    crossing_start = align_start(t, 14.0, crossing_ramps, hit_s, front_along - (suv.length_m - suv.rear_overhang_m) + 0.05)
    vehicles = [
        Vehicle("ego", "sedan", ego),
        Vehicle("crossing_suv", "suv", drive(west, t, crossing_start, 14.0, crossing_ramps)),
        Vehicle("lead", "sedan", drive(north, t, along_north(ego_u + 30.0), 12.5, [Ramp(3.0, 11.0, 1.0)])),
        Vehicle("oncoming_1", "van", drive(south, t, along_south(ego_u + 150.0), 11.0, [])),
        Vehicle("oncoming_2", "sedan", drive(south, t, along_south(ego_u + 230.0), 12.0, [Ramp(4.0, 10.0, 1.0)])),
        Vehicle("cross_traffic", "sedan", drive(east, t, align_start(t, 11.0, [], 1.8, road.cross_v_range_m[1]), 11.0, [])),
    ]
    return finish(
        "intersection",
        seed,
        vehicles,
        ("ego", "crossing_suv"),
        video_start_utc=datetime(2024, 5, 14, 9, 31, 17, 420000, tzinfo=timezone.utc),
        origin=EnuFrame(48.137154, 11.576124, 563.0),
        camera=camera_file(70.0, (1.85, 0.05, 1.30), (0.0, 3.0, 0.0), (1.1, 0.0, 1.47), hood_rows=34),
        receiver=GpsReceiver(rate_hz=1, white_uere_m=1.5, bias_sigma_m=1.4, bias_tau_s=45.0, outliers=2),
        gps_formats=("gpx",),
        world=urban_world(rng, road),
        description=" ".join(intersection.__doc__.split()),
    )


# ----------------------------------------------------------------------------------------- rear end


def rear_end(seed: int) -> ClipTruth:
    """Lyon: the ego follows a car, both stop at a red light (the ego stands still for about 3 s
    while cross traffic passes), drive off, and when the lead car brakes hard the ego brakes too
    late and runs into its rear."""
    rng = np.random.default_rng([seed, 0])
    t = time_grid(-LEAD_IN_S, MAX_CLIP_S + TAIL_S)
    sedan = PRESETS["sedan"]
    lead_preset = PRESETS["suv"]
    u_lo, ego_u, queue_gap_m, stopped_s = -250.0, 0.0, 2.6, 7.0
    ego_ramps = [Ramp(1.3, 0.0, 2.4), Ramp(9.6, 11.5, 2.0), Ramp(16.9, 0.0, 8.0, EMERGENCY_JERK_M_S3)]
    lead_ramps = [Ramp(0.7, 0.0, 2.2), Ramp(8.7, 11.0, 1.8), Ramp(15.6, 0.0, 7.0, EMERGENCY_JERK_M_S3)]
    ego_stop_u = ego_u + distance_m(t, 11.0, ego_ramps, stopped_s)
    lead_stop_u = ego_stop_u + (sedan.length_m - sedan.rear_overhang_m) + queue_gap_m + lead_preset.rear_overhang_m
    stop_line_u = lead_stop_u + (lead_preset.length_m - lead_preset.rear_overhang_m) + 1.2
    cross_half_m = Crossroads.__dataclass_fields__["cross_half_m"].default
    road = Crossroads((-20.0, -8.0), np.radians(25.0), stop_line_u + cross_half_m + 4.0 - 0.3, (u_lo, 420.0), (-300.0, 300.0))
    main, cross = road.main_centre(), road.cross_centre()
    ahead, oncoming = lane(main, -LANE_M / 2), lane(main.reversed(), -LANE_M / 2)
    leftward, rightward = lane(cross, -LANE_M / 2), lane(cross.reversed(), -LANE_M / 2)

    def along(u: float) -> float:
        return u - u_lo

    def along_oncoming(u: float) -> float:
        return oncoming.length_m - along(u)

    opposite_stop_u = road.cross_u_m + road.cross_half_m + 4.0 - 0.3
    van = PRESETS["van"]
    waiting_ramps = [Ramp(0.5, 0.0, 2.0), Ramp(9.0, 12.0, 1.8)]
    waiting_front_u = opposite_stop_u + 1.0
    cross_v0 = road.cross_v_range_m[0]
    vehicles = [
        Vehicle("ego", "sedan", drive(ahead, t, along(ego_u), 11.0, ego_ramps)),
        Vehicle("lead", "suv", drive(ahead, t, align_start(t, 11.0, lead_ramps, stopped_s, along(lead_stop_u)), 11.0, lead_ramps)),
        Vehicle("oncoming_waiting", "van", drive(oncoming, t, align_start(t, 10.0, waiting_ramps, stopped_s, along_oncoming(waiting_front_u + van.length_m - van.rear_overhang_m)), 10.0, waiting_ramps)),
        Vehicle("oncoming_2", "sedan", drive(oncoming, t, along_oncoming(ego_u + 330.0), 12.5, [])),
        Vehicle("cross_1", "sedan", drive(leftward, t, align_start(t, 12.0, [], 4.6, -cross_v0), 12.0, [])),
        Vehicle("cross_2", "suv", drive(rightward, t, align_start(t, 11.0, [], 6.0, road.cross_v_range_m[1]), 11.0, [])),
        Vehicle("cross_3", "sedan", drive(leftward, t, align_start(t, 12.5, [], 7.4, -cross_v0), 12.5, [])),
    ]
    return finish(
        "rear_end",
        seed,
        vehicles,
        ("ego", "lead"),
        video_start_utc=datetime(2023, 10, 3, 16, 47, 52, 730000, tzinfo=timezone.utc),
        origin=EnuFrame(45.757813, 4.832011, 223.0),
        camera=camera_file(62.0, (1.6, -0.02, 1.22), (0.4, 4.5, -0.8), (0.9, 0.0, 1.50)),
        receiver=GpsReceiver(rate_hz=10, white_uere_m=0.6, bias_sigma_m=1.3, bias_tau_s=40.0, outliers=3),
        gps_formats=(),
        world=urban_world(rng, road),
        description=" ".join(rear_end.__doc__.split()),
    )


# --------------------------------------------------------------------------------------- curvy road


def curvy_road(seed: int) -> ClipTruth:
    """Black Forest: on a curvy four-lane country road the ego changes to the left lane and
    accelerates past a slower car, which drifts out of its lane and sideswipes the ego (the
    slower car's left side against the ego's right side)."""
    rng = np.random.default_rng([seed, 0])
    t = time_grid(-LEAD_IN_S, MAX_CLIP_S + TAIL_S)
    run_up_m = 400.0  # road behind the ego's start, where oncoming cars drive on after passing
    pieces = straight(run_up_m + 200.0) + turn(0.45, 230.0, 60.0) + straight(40.0) + turn(-0.6, 200.0, 70.0) + straight(60.0) + turn(0.35, 260.0, 50.0) + straight(260.0)
    heading = np.radians(-15.0)
    ego_start = run_up_m + 40.0
    centre = centreline((-ego_start * np.cos(heading), -ego_start * np.sin(heading)), heading, pieces)
    right_lane, left_lane = -1.5 * LANE_M, -0.5 * LANE_M
    ego_ramps, hit_s = [Ramp(3.5, 23.0, 0.9)], 14.5
    ego_path = lane(centre, right_lane, (LaneChange(ego_start + 80.0, 70.0, right_lane, left_lane),))

    def ego_along(at_s: float) -> float:
        return ego_start + distance_m(t, 20.0, ego_ramps, at_s)

    drift = LaneChange(ego_along(hit_s) - 32.0, 55.0, right_lane, -2.7)
    slow_path = lane(centre, right_lane, (drift,))
    slow_start = align_start(t, 19.0, [], hit_s, ego_along(hit_s) + 1.6)
    oncoming_fast, oncoming_slow = lane(centre.reversed(), left_lane), lane(centre.reversed(), right_lane)

    def oncoming_start(meet_s: float, speed_m_s: float) -> float:
        """Start (on the reversed road) of an oncoming car that passes the ego at ``meet_s``."""
        return centre.length_m - ego_along(meet_s) - speed_m_s * (meet_s + LEAD_IN_S)

    vehicles = [
        Vehicle("ego", "sedan", drive(ego_path, t, ego_start, 20.0, ego_ramps)),
        Vehicle("slow_car", "sedan", drive(slow_path, t, slow_start, 19.0, [])),
        Vehicle("van_ahead", "van", drive(lane(centre, right_lane), t, slow_start + 85.0, 18.0, [])),
        Vehicle("oncoming_1", "suv", drive(oncoming_fast, t, oncoming_start(2.5, 23.0), 23.0, [])),
        Vehicle("oncoming_2", "sedan", drive(oncoming_slow, t, oncoming_start(7.0, 20.0), 20.0, [])),
        Vehicle("oncoming_3", "sedan", drive(oncoming_fast, t, oncoming_start(12.5, 24.0), 24.0, [])),
    ]
    return finish(
        "curvy_road",
        seed,
        vehicles,
        ("ego", "slow_car"),
        video_start_utc=datetime(2024, 8, 22, 13, 5, 41, 150000, tzinfo=timezone.utc),
        origin=EnuFrame(47.993512, 8.157034, 884.0),
        camera=camera_file(78.0, (1.95, 0.1, 1.36), (-0.3, 2.5, 0.6), (1.3, 0.0, 1.44), distortion=(-0.12, 0.02, 0.0, 0.0)),
        receiver=GpsReceiver(rate_hz=1, white_uere_m=1.7, bias_sigma_m=1.6, bias_tau_s=80.0, outliers=3),
        gps_formats=("csv",),
        world=rural_world(rng, centre),
        description=" ".join(curvy_road.__doc__.split()),
    )


CLIPS: dict[str, Callable[[int], ClipTruth]] = {"intersection": intersection, "rear_end": rear_end, "curvy_road": curvy_road}
DEFAULT_SEEDS = {"intersection": 11, "rear_end": 22, "curvy_road": 33}


def build_clip(name: str, seed: int | None = None) -> ClipTruth:
    """All ground truth and GPS of clip ``name`` (default seed when None), without rendering."""
    if name not in CLIPS:
        raise KeyError(f"unknown clip '{name}' (known: {', '.join(CLIPS)})")
    return CLIPS[name](DEFAULT_SEEDS[name] if seed is None else seed)
