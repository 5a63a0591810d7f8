"""Fuse: SfM + GPS -> the metric trajectory of the vehicle reference point (paper sec. 6.2, the
"least-squares fitting" of the input trajectory), or a GPS-only smoother when SfM is missing.

Order of work: each SfM model made metric and aligned to GPS (align.py: road-plane scale, robust
4-DoF Sim3, heading drift and apparent-slip noise removed, Doppler scale) -> time sync (if the
clock is unknown, timesync.py) -> standstill detection (standstill.py) -> factor graph over
nodes and steps (motion.py, gps_priors.py, graph.py) -> LM with GPS outlier rejection ->
marginals -> the GPS bias read off the scene's surveyed obstacles and removed (survey.py) ->
fuse/trajectory.csv, .geojson, .gpx (export.py). Settings and the result: config.py.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace

import numpy as np

from stages import geometry
from stages.artifacts import Run
from stages.errors import InputError
from stages.fuse import graph, gps_priors, motion, standstill, survey, timesync
from stages.fuse.align import MetricModel, align_models, model_stats, prepare_models
from stages.fuse.config import FuseConfig, FuseResult
from stages.fuse.export import output_table, write_maps
from stages.fuse.inputs import FuseInputs, Gps, SfmModel, read_inputs
from stages.geodesy import EnuFrame

STAGE = "fuse"
NO_VIDEO_RATE_HZ = 10.0
"""Output rate when the run has no video frames (GPS-only from a log alone)."""
VERTICAL_UERE_RATIO = 2.0
"""Initial vertical/horizontal GPS sigma ratio (re-estimated from the residuals)."""


def sync_clock(inputs: FuseInputs, metric: list[tuple[SfmModel, np.ndarray]], cfg: FuseConfig) -> timesync.TimeSync:
    """The GPS clock offset: as ingest gave it, or matched on the largest metric model (timesync.py)."""
    if inputs.time_sync != "assumed" and cfg.gps_clock == "as_ingested":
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
    """Spans between consecutive fixes longer than twice the GPS period."""
    dt = np.diff(gps.t_s)
    gap = np.flatnonzero(dt > 2 * gps.period_s)
    return [(float(gps.t_s[i]), float(gps.t_s[i + 1])) for i in gap]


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
    """Read the inputs, make each model metric, sync the clock, keep the fixes within the video,
    and align the models to them (align.py); the mode follows from what survives."""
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
    nodes, out_node, gps_node = motion.node_times(out_t, gps.t_s)
    still_frame, spans, thresholds = standstill.still_frames(
        nodes, gps, inputs.flow, cfg.standstill_floor_m_s, cfg.standstill_min_s, cfg.standstill_margin_s
    )
    sfm_poses, owner, short = motion.sfm_coverage(nodes, models, inputs.rig)
    init = np.where((owner >= 0)[:, None, None], sfm_poses, gps_priors.gps_initial(nodes, gps, inputs.rig))
    forward_m, forward_sigma_m = gps_priors.forward_prior(nodes, gps, float(np.median(sigma_h0)))
    yaw_prior, yaw_sigma = gps_priors.course_headings(
        nodes, gps_node, gps, init, inputs.rig, models, np.radians(cfg.course_floor_deg)
    )
    steps, step_rot_sigma, step_sigma_m, sfm_translation = motion.motion_steps(
        nodes, init, owner, short, forward_m, forward_sigma_m, models, gps, cfg
    )
    prior = graph.MotionPrior(cfg.lateral_m_rt_s, cfg.vertical_m_rt_s, cfg.tilt_rad_rt_s, cfg.yaw_rad_rt_s, cfg.abs_tilt_rad)
    problem = graph.Problem(
        nodes, init, steps, step_rot_sigma, step_sigma_m, still_frame[1:] & still_frame[:-1],
        yaw_prior, np.full(len(nodes), yaw_sigma), gps_node, gps.enu_m, gps.hdop,
        inputs.rig.antenna_m, prior, motion.sfm_steps(nodes, models, gps, inputs.rig, cfg),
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


def anchor_to_survey(run: Run, prep: Prepared, fitted: Fit, out_t: np.ndarray, poses: np.ndarray,
                     cfg: FuseConfig) -> survey.Anchor:
    """The fused path's offset from the scene's surveyed obstacles (survey.py), searched within
    survey_search_sigmas of one fix's horizontal sigma: the GPS bias is as large as a fix's error,
    whatever the path's own sigma (which averages the fixes' white noise down, not their bias)."""
    if not cfg.survey_anchor:
        return survey.Anchor("off")
    obstacles = run.scene().obstacles if (run.root / Run.SCENE).exists() else []
    fix_sigma_m = fitted.solution.uere_m[0] * float(np.median(prep.gps.hdop))
    search = survey.Search(cfg.survey_search_sigmas * fix_sigma_m, cfg.survey_kernel_m, cfg.survey_min_support,
                           cfg.survey_distinct_m, cfg.survey_max_runner_up, cfg.survey_max_drift_m_s, cfg.survey_drift_shuffles)  # fmt: skip
    found = survey.survey_anchor(obstacles, prep.models, prep.inputs.rig, out_t, poses, search)
    if obstacles and prep.models and not found.applied:
        prep.warnings.append(f"survey anchoring not applied ({found.status}); the path keeps the GPS's bias")
    return found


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
    poses = solution.poses[out_node]
    found = anchor_to_survey(run, prep, fitted, out_t, poses, cfg)
    if found.applied:
        poses = poses.copy()
        poses[:, :2, 3] -= found.at(out_t)
    table = output_table(out_t, poses, sigma)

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
        survey=asdict(found),
        wall_s=time.perf_counter() - start,
        warnings=prep.warnings,
    )
