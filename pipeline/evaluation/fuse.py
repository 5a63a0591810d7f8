"""Fuse benchmark section: per clip, trajectory errors against ground truth for GPS only,
SfM + Sim3 only, fused without survey anchoring and fused, survey anchoring's outcome, fusion wall time, and the time-sync error with the GPS clock shifted
by a known 1.5 s (``reenact bench`` adds it as a section).

Uses the run's real ``sfm/`` when the sfm stage wrote it, else synthetic SfM made from the
clip's camera ground truth (labelled ``sfm_source``); both variants run in sub-folders of the
run so the run's own artifacts are left as they are.
"""
from __future__ import annotations

import shutil
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from pipeline.evaluation import trajectory as metrics
from stages.artifacts import Run, read_camera, read_gps_table, write_gps_table
from stages.fuse import FuseConfig, run as fuse
from stages.fuse.export import TRAJECTORY_COLUMNS, output_table
from stages.fuse.motion import sfm_coverage
from stages.fuse.stage import prepare
from stages.fuse.synthetic import SfmFaults, write_synthetic_sfm
from pipeline.evaluation.ground_truth import camera_truth, vehicle_truth


KNOWN_SHIFT_S = 1.5
"""The issue's time-sync check: the clip's GPS shifted by this, and no clock given."""


def _copy_stages(run: Run, root: Path, stages: tuple[str, ...]) -> Run:
    """The artifacts of ``stages`` and the scene record (its obstacles anchor fuse) in ``root``."""
    shutil.rmtree(root, ignore_errors=True)
    for stage in stages:
        if (run.root / stage).is_dir():
            shutil.copytree(run.root / stage, root / stage)
    if (run.root / Run.SCENE).is_file():
        shutil.copy2(run.root / Run.SCENE, root / Run.SCENE)
    return Run(root, quiet=True)


def _errors(table: dict, truth: dict) -> dict:
    finite = np.isfinite(table["x"])
    if finite.sum() < 2:
        return {}
    errors = metrics.trajectory_errors({k: np.asarray(v)[finite] for k, v in table.items()}, truth)
    return {k: v for k, v in asdict(errors).items() if k != "rpe_step_s"}


def time_sync_error(run: Run, root: Path, cfg: FuseConfig) -> tuple[float, float | None]:
    """Estimated minus true GPS clock offset (s) and the estimate's sigma, with the GPS of ``run``
    shifted by KNOWN_SHIFT_S and the offset estimated whatever the scene gave."""
    shifted = _copy_stages(run, root, ("ingest", "track", "sfm"))
    gps = read_gps_table(shifted)
    write_gps_table(shifted, {**gps, "t_s": gps["t_s"] + KNOWN_SHIFT_S})
    sync = prepare(shifted, replace(cfg, gps_clock="estimate")).sync
    return sync.offset_s + KNOWN_SHIFT_S, sync.sigma_s


def bench(clip_dir: Path, run: Run) -> dict:
    """ATE, RPE(1 s), yaw RMS and speed RMS per method, fusion wall time, outliers and time sync."""
    cfg = FuseConfig()
    t = vehicle_truth(clip_dir)
    truth = {"t_s": t.t_s, "x": t.x, "y": t.y, "yaw": t.yaw, "speed": t.speed}
    work = run.root / ".fuse_bench"
    gps_run = _copy_stages(run, work / "gps_only", ("ingest", "track"))
    sfm_run = _copy_stages(run, work / "fused", ("ingest", "track", "sfm"))
    source = "real" if sfm_run.has("sfm", "poses.csv") else "synthetic"
    if source == "synthetic":
        camera = camera_truth(clip_dir)
        vehicle_from_cam = read_camera(sfm_run).vehicle_from_cam
        write_synthetic_sfm(sfm_run, camera.t_s, camera.world_from_cam, vehicle_from_cam, SfmFaults(), seed=1)
    fuse(gps_run, cfg)
    unanchored_run = _copy_stages(sfm_run, work / "unanchored", ("ingest", "track", "sfm"))
    fuse(unanchored_run, replace(cfg, survey_anchor=False))
    started = time.perf_counter()
    result = fuse(sfm_run, cfg)
    wall_s = time.perf_counter() - started
    sync_error_s, sync_sigma_s = time_sync_error(sfm_run, work / "shifted", cfg)
    out = {"sfm_source": source, "mode": result.mode, "fuse_wall_s": wall_s, "gps_outliers": result.gps_outliers,
           "time_offset_s": result.time_offset_s, "time_sync_error_s": sync_error_s, "time_sync_sigma_s": sync_sigma_s,
           "scale_drift": result.scale_drift, **survey_figures(result.survey)}  # fmt: skip
    methods = {
        "gps": gps_run.read_table("fuse", "trajectory.csv"),
        "sim3": sim3_trajectory(sfm_run, cfg),
        "fused_unanchored": unanchored_run.read_table("fuse", "trajectory.csv"),
        "fused": sfm_run.read_table("fuse", "trajectory.csv"),
    }
    for name, table in methods.items():
        out.update({f"{name}_{k}": v for k, v in _errors(table, truth).items()})
    return out


def survey_figures(survey: dict) -> dict:
    """Survey anchoring's outcome (fuse/survey.py) as bench figures."""
    return {
        "survey_status": survey["status"].split(":")[0],
        "survey_offset_m": float(np.hypot(*survey["offset_m"])),
        "survey_drift_m_s": float(np.hypot(*survey["drift_m_s"])),
        "survey_support": survey["support"],
        "survey_landmarks": survey["landmarks"],
        "survey_runner_up_ratio": survey["runner_up_ratio"],
    }


def sim3_trajectory(run: Run, cfg: FuseConfig) -> dict:
    """The SfM + Sim3-only baseline (no graph): the scaled, aligned keyframes interpolated on
    SE(3) to the frames, NaN where no model covers one; speed by the same central differences."""
    prep = prepare(run, cfg)
    t_s = prep.out_t_s
    poses, owner, _ = sfm_coverage(t_s, prep.models, prep.inputs.rig)
    covered = owner >= 0
    table = {k: np.full(len(t_s), np.nan) for k in TRAJECTORY_COLUMNS}
    table["t_s"] = t_s
    if covered.sum() >= 2:
        for k, v in output_table(t_s[covered], poses[covered], np.full(covered.sum(), np.nan)).items():
            table[k][covered] = v
    return table
