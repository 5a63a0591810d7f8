"""Fuse: SfM + GPS -> the metric trajectory of the vehicle reference point (paper sec. 6.2, the
"least-squares fitting" of the input trajectory), or a GPS-only smoother when SfM is missing.

Order of work: SfM local scale from the road plane -> time sync (if the clock is unknown) ->
robust 4-DoF Sim3 per model, its heading drift (drift.py) and apparent-slip noise (slip.py)
removed -> standstill detection -> factor graph (graph.py) -> LM with GPS
outlier rejection -> marginals -> fuse/trajectory.csv, .geojson, .gpx.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Annotated

import numpy as np
from pydantic import Field, NonNegativeFloat, PositiveFloat, PositiveInt

from stages import geometry
from stages.artifacts import Run
from stages.config import AcuteAngle, FieldProblem, Fraction, stage_config
from stages.errors import InputError
from stages.fuse import drift, graph, interpolate, scale, slip, standstill, timesync
from stages.fuse.export import write_maps
from stages.fuse.inputs import FuseInputs, Gps, Rig, SfmModel, read_inputs
from stages.geodesy import EnuFrame

STAGE = "fuse"
NO_VIDEO_RATE_HZ = 10.0
"""Output rate when the run has no video frames (GPS-only from a log alone)."""
KEY_GAP_FACTOR = 3.0
"""SfM keyframe intervals longer than this many times the median are bridged like gaps."""
VERTICAL_UERE_RATIO = 2.0
"""Initial vertical/horizontal GPS sigma ratio (re-estimated from the residuals)."""
OFFSET_GRID_POINTS = (5, 100_000)
"""Fewest offsets the time-sync grid needs for its parabolic refinement; most it may hold in memory."""


@stage_config
class FuseConfig:
    gps_uere_m: PositiveFloat = 2.0
    """Initial per-axis horizontal GPS sigma at HDOP 1; re-estimated from the residuals."""
    huber_k: PositiveFloat = 1.345
    """Huber threshold in sigmas for GPS factors (95% efficiency on Gaussian noise)."""
    outlier_gate_sigma: PositiveFloat = 3.72
    """A fix whose HDOP-normalised horizontal residual exceeds this is rejected (chi2, 2 dof, 99.9%)."""
    sfm_rotation_sigma_rad: PositiveFloat = 0.002
    """Sigma of SfM relative rotation between consecutive keyframes (bundle-adjusted, ~0.1 deg)."""
    sfm_scale_sigma: PositiveFloat = 0.05
    """Relative sigma of SfM step lengths where no road plane measures the local scale."""
    sfm_floor_sigma_m: PositiveFloat = 0.005
    """Smallest translation sigma of an SfM keyframe step (triangulation noise floor)."""
    sim3_max_rms_sigma: PositiveFloat = 2.0
    """A model whose Sim3 fit leaves a horizontal RMS above this many GPS sigmas is not used
    (a flipped or twisted reconstruction; a good one leaves about one sigma)."""
    min_sfm_coverage: Fraction = 0.3
    """Below this fraction of the clip covered by SfM models, fuse runs GPS-only."""
    scale_window_s: PositiveFloat = 2.0
    """Median window of the road-plane local scale: longer than plane-fit noise, shorter than drift."""
    road_depression_deg: tuple[AcuteAngle, AcuteAngle] = (6.0, 40.0)
    """Road points lie this far below the vehicle's horizon as seen from the camera."""
    road_lateral_ratio: PositiveFloat = 0.5
    """... and within this lateral/forward ratio (a lane-wide cone ahead)."""
    road_min_points: Annotated[int, Field(ge=3)] = 15
    """Fewest points for a road-plane fit at a keyframe (a plane needs three)."""
    road_max_tilt_deg: AcuteAngle = 10.0
    """A fitted plane tilted more than this from the vehicle's up is not the road."""
    lateral_m_rt_s: PositiveFloat = 0.02
    """Non-holonomic prior: lateral slip of the rear-axle point, random walk per sqrt(s)."""
    vertical_m_rt_s: PositiveFloat = 0.02
    """Planar prior: vertical motion in the vehicle frame, per sqrt(s)."""
    tilt_rad_rt_s: PositiveFloat = 0.01
    """Roll/pitch change per sqrt(s) (suspension motion)."""
    yaw_rad_rt_s: PositiveFloat = 0.1
    """Yaw change per sqrt(s) of the motion prior where SfM does not cover a step; GPS course and
    positions shape the turns. 0.5 let 1 Hz GPS noise into the heading (curvy_road GPS-only: RPE
    0.54 m, yaw 2.0 deg, a path the simulated car could not follow); 0.1: 0.33 m, 1.4 deg."""
    max_yaw_rate_rad_s: PositiveFloat = 1.0
    """Yaw change per step of the motion prior is at most this rate x dt (road cars turn < 1 rad/s)."""
    abs_tilt_rad: PositiveFloat = 0.05
    """Absolute roll/pitch prior about level (road grades up to ~5%)."""
    course_floor_deg: PositiveFloat = 0.2
    """Smallest sigma of a GPS course heading, whatever the measured course noise."""
    standstill_floor_m_s: PositiveFloat = 0.1
    """Standstill speed threshold never goes below this, whatever the measured speed noise."""
    standstill_min_s: NonNegativeFloat = 0.5
    """Shorter still spans get no zero-motion factors (a car does not stop for a blink)."""
    standstill_margin_s: NonNegativeFloat = 0.3
    """Still spans are shrunk by this at both ends: a car creeping off at < 0.3 m/s looks still to Doppler."""
    max_time_offset_s: PositiveFloat = 5.0
    """Time sync searches GPS clock offsets within +- this (ingest's GPS margin)."""
    time_step_s: PositiveFloat = 0.01
    """Grid step of the time-offset search before parabolic refinement."""
    max_rounds: PositiveInt = 4
    """Most LM + outlier-rejection rounds."""
    max_road_scale_spread: PositiveFloat = 0.5
    """(max - min) / median of a model's road-plane scale beyond which the plane fits are taken as
    wrong (measured: SfM's own scale drift 8-37% on the sample clips; wrong fits on real SfM points
    of intersection spread 238%)."""
    max_slip_scatter_deg: PositiveFloat = 2.0
    """A model whose apparent slip (slip.py) scatters by more than this is not used: the heading of a
    rolling car leads its path by a steady angle (measured scatter 0.09-0.33 deg with real SfM on
    five clips, 0.11-0.16 with synthetic), while a model bent at 1-1.5 deg/s scatters by 4.8-7.1 deg."""
    max_uere_ratio: PositiveFloat = 3.0
    """SfM is rejected when it makes the GPS look this many times noisier than GPS alone does
    (measured: 0.9-1.5x with sound synthetic SfM on the three sample clips; 4.7x with curvy_road's
    broken real model, 5.4x with a model turning away at 1.5 deg/s; GPS alone fits its fixes more
    closely than the truth does, so sound SfM often shows > 1x)."""

    def __post_init__(self):
        low, high = self.road_depression_deg
        if low >= high:
            raise FieldProblem("road_depression_deg", f"the lower bound {low:g} deg is not below the upper, {high:g}")
        grid = 2 * self.max_time_offset_s / self.time_step_s
        if not OFFSET_GRID_POINTS[0] <= grid <= OFFSET_GRID_POINTS[1]:
            raise FieldProblem(
                "time_step_s", f"{self.time_step_s:g} s divides the +-{self.max_time_offset_s:g} s time-offset search "
                f"(max_time_offset_s) into {grid:.0f} steps; it needs {OFFSET_GRID_POINTS[0]} to "
                f"{OFFSET_GRID_POINTS[1]}",
            )  # fmt: skip


@dataclass
class ModelStats:
    model_id: int
    keyframes: int
    t_start_s: float
    t_end_s: float
    road_plane_keyframes: int
    metres_per_unit: float
    """Median scale of the model after road-plane and GPS scaling."""
    scale_drift: float
    """(max - min) / median of the local scale applied along the model (road plane x Doppler)."""
    gps_scale_correction: float
    """Scale the GPS Sim3 applied on top of the road-plane scale (1 = the two agree)."""
    sim3_rms_m: float
    """Horizontal RMS GPS residual of the Sim3-only alignment (inliers)."""
    heading_drift_deg_s: float
    """Heading drift against the GPS course removed from the model (0: none significant)."""
    slip_sigma_deg: float | None
    """Scatter of the model's apparent slip (its sideways noise); steps within slip.SLIDE_SIGMA of it
    were put on their heading."""
    slide_steps: int
    """Keyframe steps whose slip is a slide (kept as SfM measured it): a car pushed sideways."""


@dataclass
class FuseResult:
    mode: str
    """'fused' (SfM + GPS) or 'gps_only' (GPS and the motion prior alone)."""
    mode_reason: str
    frames: int
    nodes: int
    gps_fixes: int
    gps_outside_video: int
    gps_outliers: int
    gps_outlier_t_s: list[float]
    gps_gaps: list[tuple[float, float]]
    """Spans between fixes longer than twice the GPS period (bridged by SfM and the motion prior)."""
    gps_uere_m: tuple[float, float]
    """Horizontal and vertical sigma at HDOP 1, re-estimated from the inlier residuals."""
    gps_residual_rms_m: float
    time_sync: str
    time_offset_s: float
    time_offset_sigma_s: float | None
    sfm_coverage: float
    sfm_models: list[ModelStats]
    scale: float | None
    """Metres per model unit of the largest model."""
    scale_drift: float | None
    standstill_spans: list[tuple[float, float]]
    zero_motion_steps: int
    standstill_thresholds: dict
    lm_iterations: int
    rounds: int
    sigma_xy_median_m: float
    sigma_xy_max_m: float
    wall_s: float
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class MetricModel:
    """A model with metric (road-plane scaled) poses, its local scale and its GPS alignment."""

    model: SfmModel
    local: scale.LocalScale | None
    alignment: scale.Alignment
    heading_drift_rad_s: float
    """Heading drift rate removed from the model before the final alignment (0: none significant)."""
    course_sigma_rad: float | None
    """GPS course noise measured against the model's heading (None: too few moving fixes)."""
    doppler_scale: np.ndarray
    """Per-keyframe scale correction from GPS Doppler speed applied on top of the road plane's."""
    apparent_slip: slip.Slip | None
    """Apparent slip of the keyframe steps before its noise was removed (None: too few moving steps)."""

    @property
    def scale_drift(self) -> float:
        """Spread of the local scale applied along the model (road plane x Doppler)."""
        return scale.relative_spread(self.doppler_scale * (self.local.scale if self.local is not None else 1.0))

    def step_rel_sigma(self, gps: Gps, fallback: float) -> np.ndarray:
        """Relative sigma of each keyframe step's length: the larger of the road-plane scatter and
        the scatter against Doppler speed (the fallback without either)."""
        rel = np.full(len(self.model.t_s) - 1, fallback)
        if self.local is not None:
            rel = np.maximum(self.local.rel_sigma[1:], self.local.rel_sigma[:-1])
        doppler = scale.speed_scale_scatter(self.alignment.world_from_cam, self.model.t_s, gps, standstill.DRIVING_M_S)
        return rel if doppler is None else np.maximum(rel, doppler) if self.local is not None else np.full_like(rel, doppler)


def road_view(cfg: FuseConfig) -> scale.RoadView:
    return scale.RoadView(*cfg.road_depression_deg, cfg.road_lateral_ratio, cfg.road_min_points, cfg.road_max_tilt_deg)


def metric_poses(model: SfmModel, gps: Gps, rig: Rig, cfg: FuseConfig, warnings: list[str]) -> tuple[np.ndarray, scale.LocalScale | None]:
    """Keyframe poses in metres: road-plane local scale where the road is seen, else a rough
    GPS speed ratio (the Sim3 refines the average either way). A road-plane scale that wanders
    more than monocular SfM drifts is taken as planes fitted to other surfaces, and not used."""
    local = scale.local_scale(model, rig, road_view(cfg), cfg.scale_window_s, cfg.sfm_scale_sigma) if len(model.points) else None
    if local is not None and local.drift > cfg.max_road_scale_spread:
        warnings.append(
            f"SfM model {model.model_id}: the road-plane scale spreads {100 * local.drift:.0f}% "
            f"(> {100 * cfg.max_road_scale_spread:.0f}%); GPS speed scales it instead"
        )
        local = None
    step = local.scale if local is not None else np.full(len(model.t_s), scale.rough_scale(model, gps))
    return scale.rescale(model, step), local


def sync_clock(inputs: FuseInputs, metric: list[tuple[SfmModel, np.ndarray]], cfg: FuseConfig) -> timesync.TimeSync:
    if inputs.time_sync != "assumed":
        return timesync.TimeSync(0.0, 0.0, "given")
    if not metric:
        return timesync.TimeSync(0.0, None, "not_estimable")
    model, poses = metric[0]
    world_from_vehicle = poses @ geometry.invert(inputs.rig.vehicle_from_cam)
    return timesync.estimate_offset(
        inputs.gps, model.t_s, world_from_vehicle, inputs.rig.antenna_m, cfg.max_time_offset_s, cfg.time_step_s,
        standstill.DRIVING_M_S,
    )


def gps_gaps(gps: Gps) -> list[tuple[float, float]]:
    dt = np.diff(gps.t_s)
    gap = np.flatnonzero(dt > 2 * gps.period_s)
    return [(float(gps.t_s[i]), float(gps.t_s[i + 1])) for i in gap]


def smoothed_heading(t_s: np.ndarray, gps: Gps) -> np.ndarray:
    """Heading from GPS displacements over about +-1 s, held where the car does not move."""
    half = max(1, int(round(1.0 / gps.period_s)))
    e, n = gps.enu_m[:, 0], gps.enu_m[:, 1]
    idx = np.arange(len(gps))
    lo, hi = np.clip(idx - half, 0, len(gps) - 1), np.clip(idx + half, 0, len(gps) - 1)
    yaw = np.unwrap(np.arctan2(n[hi] - n[lo], e[hi] - e[lo]))
    return np.interp(t_s, gps.t_s, yaw)


def course_noise_rad(gps: Gps, moving: np.ndarray, models: list[MetricModel]) -> float | None:
    """Sigma of the GPS course. With SfM: the scatter of the course about the largest model's
    heading (drift.py), which follows the road's curvature. Without: MAD of second differences
    / sqrt 6, which counts changes of turn rate as noise (curvy_road: 1.68 deg against the
    generator's 0.8 deg, so GPS positions outweighed the course and bent the heading, yaw RMS
    0.54 deg; about the SfM heading: 0.95 deg, yaw RMS 0.27 deg)."""
    measured = [m.course_sigma_rad for m in models if m.course_sigma_rad is not None]
    if measured:
        return measured[0]
    if moving.sum() <= 3:
        return None
    return scale.MAD_TO_SIGMA * float(np.median(np.abs(np.diff(np.unwrap(gps.course_yaw_rad[moving]), 2)))) / np.sqrt(6)


def course_headings(node_t_s: np.ndarray, gps_node: np.ndarray, gps: Gps, init: np.ndarray, rig: Rig, models, floor_rad: float):
    """Vehicle heading measured by the Doppler course at each fix node, corrected for the lever
    arm, and its sigma (course_noise_rad, at least ``floor_rad``).

    The antenna moves at v_ref + w x r: in the vehicle frame (v - w r_y, w r_x), so the course
    leads the heading by beta = atan2(w r_x, v - w r_y) in a turn (w from the initial yaw rate).
    """
    yaw = np.full(len(node_t_s), np.nan)
    moving = np.isfinite(gps.course_yaw_rad) & (np.nan_to_num(gps.speed_m_s) > standstill.DRIVING_M_S)
    if moving.sum() < 3:
        return yaw, floor_rad
    rate = np.gradient(np.unwrap(geometry.yaw_pitch_roll(init[:, :3, :3])[:, 0]), node_t_s)[gps_node]
    beta = np.arctan2(rate * rig.antenna_m[0], gps.speed_m_s - rate * rig.antenna_m[1])
    yaw[gps_node[moving]] = (gps.course_yaw_rad - beta)[moving]
    return yaw, max(course_noise_rad(gps, moving, models) or floor_rad, floor_rad)


def gps_initial(node_t_s: np.ndarray, gps: Gps, rig: Rig) -> np.ndarray:
    """Initial poses from GPS alone: antenna track interpolated, lever arm removed, level, GPS heading."""
    yaw = smoothed_heading(node_t_s, gps)
    rot = geometry.rotation_z(yaw)
    antenna = np.column_stack([np.interp(node_t_s, gps.t_s, gps.enu_m[:, i]) for i in range(3)])
    return geometry.pose(rot, antenna - rot @ rig.antenna_m)


def forward_prior(node_t_s: np.ndarray, gps: Gps, cfg: FuseConfig, sigma_h_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward step and its sigma per node pair: Doppler speed x dt when the log has speed
    (sigma_v from its measured noise, correlated over one GPS period), else GPS displacement over
    +-1 s (far weaker). Per-step sigma sigma_v sqrt(dt T) makes one period's sum sigma_v T."""
    dt = np.diff(node_t_s)
    mid = 0.5 * (node_t_s[1:] + node_t_s[:-1])
    has_speed = np.isfinite(gps.speed_m_s)
    if has_speed.sum() >= max(3, 0.5 * len(gps)):
        sigma_v = max(standstill.speed_noise_m_s(gps.speed_m_s), 0.02)
        speed = np.interp(mid, gps.t_s[has_speed], gps.speed_m_s[has_speed])
    else:
        span_s = 2.0
        sigma_v = np.sqrt(2) * sigma_h_m / span_s
        half = max(1, int(round(span_s / 2 / gps.period_s)))
        v = np.linalg.norm(gps.enu_m[2 * half :, :2] - gps.enu_m[: -2 * half, :2], axis=1) / (
            gps.t_s[2 * half :] - gps.t_s[: -2 * half]
        )
        speed = np.interp(mid, gps.t_s[half:-half], v) if len(v) else np.zeros_like(mid)
    return speed * dt, sigma_v * np.sqrt(dt * gps.period_s)


def sfm_steps(node_t_s: np.ndarray, models: list[MetricModel], gps: Gps, rig: Rig, cfg: FuseConfig) -> list:
    """Between-keyframe relative vehicle motion of every aligned model, on the matching nodes.

    A scale error persists over about ``scale_window_s``, so each step's sigma is inflated by
    sqrt(keyframes per window): independent per-step errors then sum to the correlated error
    of a whole window, sigma_rel x window length, instead of averaging away.
    """
    cam_from_vehicle = geometry.invert(rig.vehicle_from_cam)
    steps = []
    for m in models:
        node = nearest(node_t_s, m.model.t_s)
        world_from_vehicle = m.alignment.world_from_cam @ cam_from_vehicle
        rel = geometry.relative_steps(world_from_vehicle)
        length = np.linalg.norm(rel[:, :3, 3], axis=1)
        per_window = max(1.0, cfg.scale_window_s / float(np.median(np.diff(m.model.t_s))))
        rel_sigma = m.step_rel_sigma(gps, cfg.sfm_scale_sigma) * np.sqrt(per_window)
        sigma_t = np.hypot(rel_sigma * length, cfg.sfm_floor_sigma_m)
        steps += [
            (int(node[k]), int(node[k + 1]), rel[k], cfg.sfm_rotation_sigma_rad, float(sigma_t[k]))
            for k in range(len(rel))
            if node[k + 1] > node[k]
        ]
    return steps


def sfm_coverage(node_t_s: np.ndarray, models: list[MetricModel], rig: Rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-from-vehicle of the Sim3-aligned SfM at each node (spline-interpolated between
    keyframes, interpolate.py), the rank of the model covering it (-1: none; the largest model wins overlaps),
    and whether its keyframe interval is short enough to trust the interpolated translation.

    A keyframe interval longer than KEY_GAP_FACTOR x the model's median is not: parallax-chosen
    keyframes thin out when the car slows or stops, and a constant twist across a stop is
    wrong. Its rotation still is (and the interval's end-to-end SfM factor still holds).
    """
    poses = np.tile(np.eye(4), (len(node_t_s), 1, 1))
    owner = np.full(len(node_t_s), -1)
    short = np.zeros(len(node_t_s), bool)
    for rank, m in reversed(list(enumerate(models))):
        inside = (node_t_s >= m.model.t_s[0]) & (node_t_s <= m.model.t_s[-1])
        k = np.clip(np.searchsorted(m.model.t_s, node_t_s, side="right") - 1, 0, len(m.model.t_s) - 2)
        interval = np.diff(m.model.t_s)
        wfc = interpolate.smooth_poses(m.model.t_s, m.alignment.world_from_cam, node_t_s[inside], KEY_GAP_FACTOR)
        poses[inside] = wfc @ geometry.invert(rig.vehicle_from_cam)
        owner[inside] = rank
        short[inside] = interval[k[inside]] <= KEY_GAP_FACTOR * np.median(interval)
    return poses, owner, short


def motion_steps(node_t_s, init, owner, short, forward_m, forward_sigma_m, models, gps, cfg: FuseConfig):
    """Motion prior per node pair. Inside a model: the SfM relative rotation interpolated between
    keyframes (sigma of one keyframe step scaled by sqrt of the step's share), and within short
    keyframe intervals its translation too (forward sigma that of the model's scale). Elsewhere:
    identity rotation, and no sideways or vertical motion with the forward step from GPS speed.
    Also returns where the step's translation is SfM's (there the GPS speed gets its own factor)."""
    dt = np.diff(node_t_s)
    sfm_rel = geometry.relative_steps(init)
    rotating = (owner[:-1] >= 0) & (owner[:-1] == owner[1:])
    moving = rotating & short[:-1] & short[1:]
    steps = geometry.pose(np.where(rotating[:, None, None], sfm_rel[:, :3, :3], np.eye(3)), np.zeros((len(dt), 3)))
    steps[:, 0, 3] = forward_m
    steps[moving, :3, 3] = sfm_rel[moving, :3, 3]
    sigma_fwd = forward_sigma_m.copy()
    # yaw as a random walk, but never faster per step than a car turns (the walk is loose over
    # seconds, so GPS shapes turns, and tight over a frame, so a sliding car does not spin)
    yaw_sigma = np.minimum(cfg.yaw_rad_rt_s * np.sqrt(dt), cfg.max_yaw_rate_rad_s * dt)
    rot_sigma = np.column_stack([cfg.tilt_rad_rt_s * np.sqrt(dt)] * 2 + [yaw_sigma])
    for rank, m in enumerate(models):
        key_dt = float(np.median(np.diff(m.model.t_s)))
        own = rotating & (owner[:-1] == rank)
        rot_sigma[own] = cfg.sfm_rotation_sigma_rad * np.sqrt(dt[own] / key_dt)[:, None]
        own &= moving
        rel = float(np.median(m.step_rel_sigma(gps, cfg.sfm_scale_sigma))) * np.sqrt(max(1.0, cfg.scale_window_s / key_dt))
        sigma_fwd[own] = np.hypot(rel * np.abs(steps[own, 0, 3]), cfg.sfm_floor_sigma_m * np.sqrt(dt[own] / key_dt))
    return steps, rot_sigma, sigma_fwd, moving


def nearest(sorted_t_s: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Index of the nearest element of ``sorted_t_s`` to each of ``t_s``."""
    right = np.clip(np.searchsorted(sorted_t_s, t_s), 1, len(sorted_t_s) - 1)
    return np.where(np.abs(sorted_t_s[right - 1] - t_s) <= np.abs(sorted_t_s[right] - t_s), right - 1, right)


def node_times(out_t_s: np.ndarray, gps_t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes at every output time and every GPS epoch (a fix within 1 ms of a frame shares it)."""
    extra = gps_t_s[np.abs(out_t_s[nearest(out_t_s, gps_t_s)] - gps_t_s) > 1e-3]
    nodes = np.unique(np.concatenate([out_t_s, extra]))
    return nodes, nearest(nodes, out_t_s), nearest(nodes, gps_t_s)


TRAJECTORY_COLUMNS = ("t_s", "x", "y", "z", "yaw", "pitch", "roll", "speed", "sigma_xy")


def output_table(t_s: np.ndarray, poses: np.ndarray, sigma_xy_m: np.ndarray) -> dict:
    ypr = geometry.yaw_pitch_roll(poses[:, :3, :3])
    xyz = poses[:, :3, 3]
    velocity = np.gradient(xyz[:, :2], t_s, axis=0)
    return {
        "t_s": t_s, "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "yaw": np.unwrap(ypr[:, 0]),
        "pitch": ypr[:, 1], "roll": ypr[:, 2], "speed": np.linalg.norm(velocity, axis=1), "sigma_xy": sigma_xy_m,
    }  # fmt: skip


def prepare_models(inputs: FuseInputs, cfg: FuseConfig, warnings: list[str]):
    """Metric poses (road-plane or rough scale) of each model that spans some time."""
    metric = []
    for model in inputs.models:
        if model.duration_s <= 0:
            continue
        poses, local = metric_poses(model, inputs.gps, inputs.rig, cfg, warnings)
        metric.append((model, poses, local))
    return metric


def without_heading_drift(alignment: scale.Alignment, gps: Gps, rig: Rig, cfg: FuseConfig, model_id: int, warnings):
    """The aligned keyframe poses with a significant heading drift removed (drift.py), its rate,
    and the course noise about the drift line (None when too few fixes move)."""
    world_from_vehicle = alignment.world_from_cam @ geometry.invert(rig.vehicle_from_cam)
    found = drift.heading_drift(alignment.t_key_s, world_from_vehicle, gps, rig.antenna_m, standstill.DRIVING_M_S, cfg.huber_k)
    if found is None:
        return alignment.world_from_cam, 0.0, None
    if not found.significant:
        return alignment.world_from_cam, 0.0, found.course_sigma_rad
    warnings.append(
        f"SfM model {model_id}: heading drifts {np.degrees(found.rate_rad_s):+.2f} deg/s "
        f"(+- {np.degrees(found.sigma_rad_s):.2f}) against the GPS course; removed"
    )
    removed = drift.remove_drift(alignment.t_key_s, world_from_vehicle, found.rate_rad_s) @ rig.vehicle_from_cam
    return removed, found.rate_rad_s, found.course_sigma_rad


def without_slip_noise(t_key_s: np.ndarray, world_from_cam: np.ndarray, rig: Rig) -> tuple[np.ndarray, slip.Slip | None]:
    """Metric keyframe poses with the noise of their apparent slip removed (slip.py), and the slip."""
    cam_from_vehicle = geometry.invert(rig.vehicle_from_cam)
    found = slip.apparent_slip(t_key_s, world_from_cam @ cam_from_vehicle, standstill.DRIVING_M_S)
    if found is None:
        return world_from_cam, None
    return slip.without_slip_noise(world_from_cam @ cam_from_vehicle, found) @ rig.vehicle_from_cam, found


def align_models(metric, gps: Gps, rig: Rig, cfg: FuseConfig, sigma_h0: np.ndarray, path, warnings) -> list[MetricModel]:
    """Per model: Sim3 to GPS, direction checked, heading drift and slip noise removed, Doppler
    local-scale correction, Sim3 again; models that disagree with GPS or with a rolling car dropped."""
    out = []
    for model, poses, local in metric:
        try:
            alignment = scale.align_to_gps(poses, model.t_s, gps, sigma_h0, rig, cfg.huber_k, cfg.outlier_gate_sigma)
        except ValueError:
            warnings.append(f"SfM model {model.model_id} overlaps fewer than three GPS fixes; not used")
            continue
        scale.check_direction(alignment, gps, sigma_h0, rig, path)
        world_from_cam, drift_rad_s, course_sigma_rad = without_heading_drift(alignment, gps, rig, cfg, model.model_id, warnings)
        world_from_cam, found_slip = without_slip_noise(model.t_s, world_from_cam, rig)
        if found_slip is not None and found_slip.sigma_rad > np.radians(cfg.max_slip_scatter_deg):
            warnings.append(
                f"SfM model {model.model_id}: its path and heading disagree by a varying "
                f"{np.degrees(found_slip.sigma_rad):.1f} deg (> {cfg.max_slip_scatter_deg} deg): not a rolling car; not used"
            )
            continue
        correction = scale.doppler_correction(
            world_from_cam, model.t_s, gps, standstill.DRIVING_M_S, standstill.speed_noise_m_s(gps.speed_m_s)
        )
        corrected = scale.rescale(replace(model, world_from_cam=world_from_cam), correction)
        doppler = bool(np.any(correction != 1.0))
        alignment = scale.align_to_gps(
            corrected, model.t_s, gps, sigma_h0, rig, cfg.huber_k, cfg.outlier_gate_sigma, with_scale=not doppler
        )
        rms_m = float(np.sqrt(np.mean(alignment.residual_m[alignment.inlier] ** 2)))
        inlier_fraction = float(alignment.inlier.mean())
        if inlier_fraction < 0.5 or rms_m > cfg.sim3_max_rms_sigma * float(np.median(sigma_h0[alignment.gps_used])):
            warnings.append(
                f"SfM model {model.model_id} disagrees with GPS (Sim3 RMS {rms_m:.1f} m, {100 * inlier_fraction:.0f}% "
                "of fixes inliers): a degenerate reconstruction; not used"
            )
            continue
        out.append(MetricModel(model, local, alignment, drift_rad_s, course_sigma_rad, correction, found_slip))
    return out


def model_stats(m: MetricModel) -> ModelStats:
    raw = np.linalg.norm(np.diff(m.model.world_from_cam[:, :3, 3], axis=0), axis=1)
    metric = np.linalg.norm(np.diff(m.alignment.world_from_cam[:, :3, 3], axis=0), axis=1)
    moving = raw > 1e-9
    a = m.alignment
    return ModelStats(
        model_id=m.model.model_id,
        keyframes=len(m.model.t_s),
        t_start_s=float(m.model.t_s[0]),
        t_end_s=float(m.model.t_s[-1]),
        road_plane_keyframes=int(m.local.measured.sum()) if m.local is not None else 0,
        metres_per_unit=float(np.median(metric[moving] / raw[moving])) if moving.any() else float("nan"),
        scale_drift=m.scale_drift,
        gps_scale_correction=a.scale,
        sim3_rms_m=float(np.sqrt(np.mean(a.residual_m[a.inlier] ** 2))),
        heading_drift_deg_s=float(np.degrees(m.heading_drift_rad_s)),
        slip_sigma_deg=float(np.degrees(m.apparent_slip.sigma_rad)) if m.apparent_slip is not None else None,
        slide_steps=int(m.apparent_slip.slide.sum()) if m.apparent_slip is not None else 0,
    )


@dataclass(frozen=True)
class Prepared:
    """Inputs after time sync and per-model scaling and alignment: what the graph is built from."""

    inputs: FuseInputs
    out_t_s: np.ndarray
    gps: Gps
    gps_outside: int
    sync: timesync.TimeSync
    coverage: float
    models: list[MetricModel]
    mode: str
    reason: str
    warnings: list[str]


def prepare(run: Run, cfg: FuseConfig) -> Prepared:
    inputs = read_inputs(run)
    warnings: list[str] = []
    out_t = inputs.frame_t_s
    if len(out_t) == 0:
        out_t = np.arange(inputs.gps.t_s[0], inputs.gps.t_s[-1], 1.0 / NO_VIDEO_RATE_HZ)
    metric = prepare_models(inputs, cfg, warnings)
    coverage = sum(m.duration_s for m, _, _ in metric) / max(float(out_t[-1] - out_t[0]), 1e-9)
    sync = sync_clock(inputs, [(m, p) for m, p, _ in metric], cfg)
    gps_all = inputs.gps.shifted(sync.offset_s)
    # fixes up to one period beyond the video still anchor its first and last frames
    period_s = inputs.gps.period_s
    inside = (gps_all.t_s >= out_t[0] - period_s) & (gps_all.t_s <= out_t[-1] + period_s)
    if inside.sum() < 2:
        raise InputError(run.path("ingest", "gps.csv"), "fewer than two GPS fixes within the video after time sync")
    gps = gps_all.take(inside)
    use_sfm = coverage >= cfg.min_sfm_coverage
    sigma_h0 = cfg.gps_uere_m * gps.hdop
    models = align_models(metric, gps, inputs.rig, cfg, sigma_h0, run.path("sfm", "poses.csv"), warnings) if use_sfm else []
    reason = (
        "SfM and GPS fused" if models
        else "no SfM poses" if not inputs.models
        else "no SfM model is usable (see warnings)" if use_sfm
        else f"SfM covers {100 * coverage:.0f}% of the clip (< {100 * cfg.min_sfm_coverage:.0f}%)"
    )  # fmt: skip
    return Prepared(
        inputs, out_t, gps, int((~inside).sum()), sync, coverage, models, "fused" if models else "gps_only", reason, warnings
    )


@dataclass
class Fit:
    """The factor graph of one set of SfM models and its solution."""

    nodes: np.ndarray
    out_node: np.ndarray
    problem: graph.Problem
    solution: graph.Solution
    spans: list
    thresholds: dict


def fit(prep: Prepared, models: list[MetricModel], cfg: FuseConfig) -> Fit:
    """Build the graph over frames and GPS epochs from ``models`` (none: GPS-only) and solve it."""
    inputs, out_t, gps = prep.inputs, prep.out_t_s, prep.gps
    sigma_h0 = cfg.gps_uere_m * gps.hdop
    nodes, out_node, gps_node = node_times(out_t, gps.t_s)
    still_frame, spans, thresholds = standstill.still_frames(
        nodes, gps, inputs.flow, cfg.standstill_floor_m_s, cfg.standstill_min_s, cfg.standstill_margin_s
    )
    sfm_poses, owner, short = sfm_coverage(nodes, models, inputs.rig)
    init = np.where((owner >= 0)[:, None, None], sfm_poses, gps_initial(nodes, gps, inputs.rig))
    forward_m, forward_sigma_m = forward_prior(nodes, gps, cfg, float(np.median(sigma_h0)))
    yaw_prior, yaw_sigma = course_headings(nodes, gps_node, gps, init, inputs.rig, models, np.radians(cfg.course_floor_deg))
    steps, step_rot_sigma, step_sigma_m, sfm_translation = motion_steps(nodes, init, owner, short, forward_m, forward_sigma_m, models, gps, cfg)
    prior = graph.MotionPrior(cfg.lateral_m_rt_s, cfg.vertical_m_rt_s, cfg.tilt_rad_rt_s, cfg.yaw_rad_rt_s, cfg.abs_tilt_rad)
    problem = graph.Problem(
        nodes, init, steps, step_rot_sigma, step_sigma_m, still_frame[1:] & still_frame[:-1],
        yaw_prior, np.full(len(nodes), yaw_sigma), gps_node, gps.enu_m, gps.hdop,
        inputs.rig.antenna_m, prior, sfm_steps(nodes, models, gps, inputs.rig, cfg),
        np.where(sfm_translation, forward_m, np.nan), forward_sigma_m,
    )  # fmt: skip
    uere0 = (cfg.gps_uere_m, VERTICAL_UERE_RATIO * cfg.gps_uere_m)
    solution = graph.solve(problem, uere0, cfg.huber_k, cfg.outlier_gate_sigma, cfg.max_rounds)
    return Fit(nodes, out_node, problem, solution, spans, thresholds)


def consistent_fit(prep: Prepared, cfg: FuseConfig) -> tuple[Fit, Prepared]:
    """The fused fit, unless SfM and GPS disagree: then the GPS-only fit, with a warning.

    Disagreement shows as GPS noise: where SfM is wrong, the fit explains the difference by a
    UERE re-estimated far above what the same fixes need without SfM.
    """
    if not prep.models:
        return fit(prep, [], cfg), prep
    fused, alone = fit(prep, prep.models, cfg), fit(prep, [], cfg)
    ratio = fused.solution.uere_m[0] / alone.solution.uere_m[0]
    if ratio <= cfg.max_uere_ratio:
        return fused, prep
    warning = (
        f"SfM disagrees with GPS: fused GPS sigma {fused.solution.uere_m[0]:.2f} m at HDOP 1 against "
        f"{alone.solution.uere_m[0]:.2f} m without SfM ({ratio:.1f}x > {cfg.max_uere_ratio}); used GPS only"
    )
    return alone, replace(prep, models=[], mode="gps_only", reason="SfM disagrees with GPS", warnings=[*prep.warnings, warning])


def run(run: Run, cfg: FuseConfig) -> FuseResult:
    start = time.perf_counter()
    fitted, prep = consistent_fit(prepare(run, cfg), cfg)
    inputs, out_t, gps, sync, models = prep.inputs, prep.out_t_s, prep.gps, prep.sync, prep.models
    solution, out_node = fitted.solution, fitted.out_node
    try:
        sigma = graph.sigma_xy(solution, out_node)
    except RuntimeError:  # GTSAM's Cholesky of a nearly indeterminate system; LM's damping hid it
        sigma = np.full(len(out_node), np.nan)
        prep.warnings.append("marginal covariances could not be computed (nearly indeterminate system); sigma_xy is empty")
    table = output_table(out_t, solution.poses[out_node], sigma)

    origin = run.read_json("ingest", "origin.json")
    run.write_table(STAGE, "trajectory.csv", table)
    write_maps(run.dir(STAGE), EnuFrame(origin["lat"], origin["lon"], origin["alt"]), table, {"mode": prep.mode})

    stats = [model_stats(m) for m in models]
    return FuseResult(
        mode=prep.mode,
        mode_reason=prep.reason,
        frames=len(inputs.frame_t_s),
        nodes=len(fitted.nodes),
        gps_fixes=len(gps),
        gps_outside_video=prep.gps_outside,
        gps_outliers=int((~solution.gps_inlier).sum()),
        gps_outlier_t_s=[float(t) for t in gps.t_s[~solution.gps_inlier]],
        gps_gaps=gps_gaps(gps),
        gps_uere_m=solution.uere_m,
        gps_residual_rms_m=float(np.sqrt(np.mean(solution.res_h_m[solution.gps_inlier] ** 2))),
        time_sync=sync.method,
        time_offset_s=sync.offset_s,
        time_offset_sigma_s=sync.sigma_s,
        sfm_coverage=float(min(prep.coverage, 1.0)),
        sfm_models=stats,
        scale=stats[0].metres_per_unit if stats else None,
        scale_drift=stats[0].scale_drift if stats else None,
        standstill_spans=fitted.spans,
        zero_motion_steps=int(fitted.problem.still_step.sum()),
        standstill_thresholds=fitted.thresholds,
        lm_iterations=solution.iterations,
        rounds=solution.rounds,
        sigma_xy_median_m=float(np.median(sigma)),
        sigma_xy_max_m=float(np.max(sigma)),
        wall_s=time.perf_counter() - start,
        warnings=prep.warnings,
    )
