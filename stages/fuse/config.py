"""Fuse's settings (FuseConfig, overridable from the scene file) and what it reports (FuseResult,
written as fuse/stats.json, with one ModelStats per SfM model used)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Literal

from pydantic import Field, NonNegativeFloat, NonNegativeInt, PositiveFloat, PositiveInt

from stages.config import AcuteAngle, FieldProblem, Fraction, stage_config

OFFSET_GRID_POINTS = (5, 100_000)
"""Fewest offsets the time-sync grid needs for its parabolic refinement; most it may hold in memory."""


@stage_config
class FuseConfig:
    gps_clock: Literal["as_ingested", "estimate"] = "as_ingested"
    """``as_ingested``: the GPS clock offset the scene gave (video_start_utc or time_offset_s) is
    trusted, and estimated only where it gave none; ``estimate``: always matched on the SfM
    motion, e.g. to check a camera clock one doubts."""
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
    survey_anchor: bool = True
    """Translate the fused path onto the scene's surveyed obstacles where SfM points show them
    (survey.py); off: the path keeps the GPS's own bias."""
    survey_kernel_m: PositiveFloat = 0.2
    """A point counts fully on an obstacle's outline and not at all this far off it. Measured on
    the three sample clips with a constant offset and a per-point score (fused ATE against the
    truth): 0.1 m finds too few points on curvy_road's posts, 0.3-0.4 m blurs intersection's peak
    (ATE 0.30 against 0.27 m at 0.2)."""
    survey_search_sigmas: PositiveFloat = 3.0
    """The offset is searched within this many horizontal sigmas of one fix (UERE x HDOP): a
    2-D Gaussian lies within 3 sigmas 99% of the time. The path's own sigma_xy does not bound the
    bias: rear_end's 10 Hz fixes give 0.07 m against a 0.75 m bias."""
    survey_min_support: PositiveFloat = 5.0
    """Least support (the peak's score: per obstacle, the root of its points' weights, summed)
    for the offset to be applied: five obstacles with a point each, or fewer with more. The
    sample clips' peaks hold 8.7 (curvy_road), 30 (rear_end) and 50 (intersection)."""
    survey_distinct_m: PositiveFloat = 1.0
    """An offset this far from the peak is a rival; it must score below survey_max_runner_up of it."""
    survey_max_drift_m_s: NonNegativeFloat = 0.05
    """Fastest change of the offset searched (0: a constant offset). Measured on intersection, the
    one clip whose drift passes survey_drift_shuffles (ATE / distance at first contact / RPE 1 s
    against the truth, m): 0.28 / 0.49 / 0.083 with a constant offset, 0.12 / 0.10 / 0.090 at
    0.05 m/s; at 0.1, 0.16 / 0.18 / 0.098 (with the earlier per-point score; the along-track
    drift is the weakly seen one)."""
    survey_drift_shuffles: NonNegativeInt = 19
    """The drift is kept only when it fits the points better than it fits them with their times
    shuffled, every one of this many times (19: a permutation test at p < 0.05; 0: always kept).
    Kept always, rear_end's drift cost RPE 0.020 -> 0.025 m and curvy_road's 0.108 -> 0.144 m."""
    survey_max_runner_up: Fraction = 0.8
    """Measured: the true offset's rivals score 0.35 (rear_end), 0.59 (curvy_road) and 0.73
    (intersection); a row of evenly spaced posts, a near tie, over 0.8 (tests/test_fuse_survey.py)."""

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
    survey: dict
    """Survey anchoring (survey.Anchor): status, offset_m (fused minus surveyed, east and north, at
    reference_t_s), drift_m_s, support, support_at_zero, landmarks, runner_up_ratio, drift_gain,
    drift_null_gain."""
    wall_s: float
    warnings: list[str] = field(default_factory=list)
