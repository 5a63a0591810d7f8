"""The whole pipeline on every sample clip (the `pipeline_run` fixture of conftest), against the truth."""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from pipeline.evaluation import trajectory as metrics
from pipeline.evaluation.fuse import time_sync_error
from pipeline.evaluation.ground_truth import camera_truth, crash_facts, gps_truth, vehicle_truth
from pipeline.registry import STAGES
from stages import geometry
from stages.artifacts import read_json
from stages.compare.inputs import read_inputs
from stages.fuse import FuseConfig

pytestmark = pytest.mark.slow  # the whole pipeline on every sample clip


def gps_floor_m(clip, duration_s: float) -> float:
    """The magnitude of the mean horizontal GPS error over the clip's inlier fixes."""
    g = gps_truth(clip)
    inside = (g["t_s"] >= 0) & (g["t_s"] <= duration_s) & (g["outlier"] == 0)
    return float(np.hypot(g["e_err"][inside].mean(), g["n_err"][inside].mean()))


def fused_errors(clip, run) -> metrics.TrajectoryErrors:
    est = run.read_table("fuse", "trajectory.csv")
    t = vehicle_truth(clip)
    return metrics.trajectory_errors(est, {"t_s": t.t_s, "x": t.x, "y": t.y, "yaw": t.yaw, "speed": t.speed})


def test_every_stage_finishes(pipeline_run):
    _, run = pipeline_run
    manifest = read_json(run.root / "run.json")
    assert {k: v["status"] for k, v in manifest["stages"].items()} == dict.fromkeys((s.name for s in STAGES), "done")


def test_the_fused_trajectory_is_as_good_as_the_gps_bias_allows(pipeline_run):
    clip, run = pipeline_run
    duration_s = run.read_json("ingest", "stats.json")["duration_s"]
    errors = fused_errors(clip, run)
    assert errors.ate_m <= gps_floor_m(clip, duration_s) + 0.3


def test_the_surveyed_obstacles_anchor_the_path_and_take_out_the_gps_bias(pipeline_run):
    """SfM points on the scene's obstacles give the offset of the fused path: once removed, the
    path is within 0.3 m of the truth (RMS), under half of the GPS's own mean error."""
    clip, run = pipeline_run
    survey = run.read_json("fuse", "stats.json")["survey"]
    assert survey["status"] == "applied" and survey["landmarks"] >= 5
    duration_s = run.read_json("ingest", "stats.json")["duration_s"]
    assert fused_errors(clip, run).ate_m <= min(0.3, 0.5 * gps_floor_m(clip, duration_s))


def test_the_fused_trajectory_meets_the_relative_yaw_and_speed_bounds(pipeline_run):
    clip, run = pipeline_run
    errors = fused_errors(clip, run)
    assert run.read_json("fuse", "stats.json")["mode"] == "fused"
    assert errors.yaw_rms_deg <= 0.5
    assert errors.speed_rms_m_s <= 0.2
    assert errors.rpe_m <= 0.15


def test_zero_motion_factors_only_in_a_true_standstill(pipeline_run):
    """Standstill is found from the real KLT flow and the GPS speed; the truth must stand still there."""
    clip, run = pipeline_run
    stats, truth = run.read_json("fuse", "stats.json"), vehicle_truth(clip)
    for a, b in stats["standstill_spans"]:
        assert truth.speed[(truth.t_s >= a) & (truth.t_s <= b)].max() < 0.05
    still_s = np.sum(truth.speed < 0.05) * np.median(np.diff(truth.t_s))
    assert (stats["zero_motion_steps"] > 0) == (still_s >= 1.0)  # a clip whose car stops has it found


def test_a_known_gps_clock_shift_is_recovered_from_the_real_front_end(pipeline_run, tmp_path):
    """The clip's GPS 1.5 s late and no clock given: the speed and course profiles of the real
    SfM model find the offset within 0.1 s."""
    _, run = pipeline_run
    error_s, sigma_s = time_sync_error(run, tmp_path / "shifted", FuseConfig())
    assert abs(error_s) <= 0.1 and sigma_s < 0.1


def test_every_injected_gps_outlier_in_the_clip_is_rejected(pipeline_run):
    clip, run = pipeline_run
    g = gps_truth(clip)
    duration_s = run.read_json("ingest", "stats.json")["duration_s"]
    outliers = g["t_s"][(g["outlier"] == 1) & (g["t_s"] >= 0) & (g["t_s"] <= duration_s)]
    rejected = np.asarray(run.read_json("fuse", "stats.json")["gps_outlier_t_s"])
    assert len(outliers) > 0
    assert all(np.any(np.abs(rejected - t) < 1e-3) for t in outliers)


def test_the_simulated_car_follows_the_fused_trajectory_up_to_the_crash(pipeline_run):
    """Up to its release at its first contact in the simulation (from there physics carries it)."""
    clip, run = pipeline_run
    fused, table = run.read_table("fuse", "trajectory.csv"), run.read_table("simulate", "trajectories.csv")
    stats = run.read_json("simulate", "stats.json")
    ego = table["vehicle"] == run.scene().ego.name
    simulated = {k: table[k][ego] for k in ("t_s", "x", "y")}
    release_t_s = stats["contact_t_s"] if stats["contact_t_s"] is not None else np.inf
    before = fused["t_s"] < min(crash_facts(clip)["first_contact_t_s"], release_t_s)
    t = fused["t_s"][before]
    gap = np.hypot(np.interp(t, simulated["t_s"], simulated["x"]) - fused["x"][before],
                   np.interp(t, simulated["t_s"], simulated["y"]) - fused["y"][before])  # fmt: skip
    assert not stats["diverged"]
    # Looser than on the ground truth (5 cm): the fused path carries the SfM keyframes' kinks.
    assert np.sqrt(np.mean(gap**2)) <= 0.10 and gap.max() <= 1.0


def _boxes_px(inputs, vehicle, world_from_vehicle, cam_from_world):
    """Per frame, the pixel bounding rectangle (x0, y0, x1, y1) of the vehicle's body box, and
    whether it lies wholly in view; and its distance from the camera."""
    corners = geometry.transform_points(cam_from_world[:, None], geometry.transform_points(world_from_vehicle[:, None], vehicle.box_corners()[None]))
    rect, inside = np.full((len(corners), 4), np.nan), np.zeros(len(corners), bool)
    for k in np.flatnonzero(np.all(corners[..., 2] > 0.5, axis=1)):
        px = cv2.projectPoints(corners[k], np.zeros(3), np.zeros(3), inputs.matrix(), inputs.distortion())[0][:, 0]
        rect[k] = (*px.min(axis=0), *px.max(axis=0))
        inside[k] = rect[k, 0] >= 0 and rect[k, 1] >= 0 and rect[k, 2] < inputs.camera.width and rect[k, 3] < inputs.camera.height
    return rect, inside, np.linalg.norm(corners.mean(axis=1), axis=1)


def _iou(a, b):
    w = np.clip(np.minimum(a[:, 2], b[:, 2]) - np.maximum(a[:, 0], b[:, 0]), 0, None)
    h = np.clip(np.minimum(a[:, 3], b[:, 3]) - np.maximum(a[:, 1], b[:, 1]), 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    return w * h / (area(a) + area(b) - w * h)


def test_the_overlay_outlines_each_vehicle_where_the_video_shows_it(pipeline_run):
    """Before first contact, each other vehicle's box drawn where physics and the fused camera put
    it overlaps the box of the same vehicle on its true path seen through the true camera: median
    IoU >= 0.5 over the frames where it is wholly in view and nearer than 60 m."""
    clip, run = pipeline_run
    inputs = read_inputs(run)
    t = inputs.frame_t_s[inputs.frame_t_s < crash_facts(clip)["first_contact_t_s"]]
    camera = camera_truth(clip)
    assert np.allclose(camera.t_s[: len(t)], t)
    true_cam_from_world = geometry.invert(camera.world_from_cam[: len(t)])
    for vehicle in (v for v in inputs.vehicles if v.name != inputs.ego):
        truth = vehicle_truth(clip, vehicle.name)
        true_vehicle = replace(vehicle, t_s=truth.t_s, xyz=np.column_stack([truth.x, truth.y, truth.z]), yaw=truth.yaw)
        drawn, drawn_in, _ = _boxes_px(inputs, vehicle, vehicle.world_from_vehicle(t), geometry.invert(inputs.world_from_cam(t)))
        seen, seen_in, distance = _boxes_px(inputs, true_vehicle, true_vehicle.world_from_vehicle(t), true_cam_from_world)
        judged = seen_in & drawn_in & (distance < 60.0)
        if judged.sum() >= 5:
            assert np.median(_iou(drawn[judged], seen[judged])) >= 0.5, vehicle.name


def test_the_recording_shows_the_sfm_points_on_the_road_the_car_drove(pipeline_run):
    """The SfM points are placed by the estimated cameras: those beside the driven path (within
    4 m of it) lie mostly on the road, their median height within 0.3 m of the path's."""
    from scipy.spatial import cKDTree

    from stages.compare.inputs import sfm_points_in_world
    from test_compare_stage import rows_per_entity

    clip, run = pipeline_run
    inputs = read_inputs(run)
    xyz, _ = sfm_points_in_world(inputs)
    path = inputs.fused.world_from_vehicle[:, :3, 3]
    distance, nearest = cKDTree(path[:, :2]).query(xyz[:, :2])
    beside = distance < 4.0
    assert beside.sum() >= 100
    assert abs(np.median(xyz[beside, 2] - path[nearest[beside], 2])) <= 0.3
    rows = rows_per_entity(run.path("compare", "recording.rrd"))
    assert {"/world/sfm/points", "/world/sfm/cameras/0", "/world/fused/sigma"} <= set(rows)
    assert rows["/world/camera"] == len(inputs.frame_t_s)


def _before(table: dict, rows: np.ndarray, t_end_s: float) -> dict:
    rows = rows & (table["t_s"] < t_end_s)
    return {k: table[k][rows] for k in ("t_s", "x", "y", "yaw", "speed")}


def test_the_simulated_car_is_no_farther_from_the_truth_than_the_fused_path_and_raises_no_flag(pipeline_run):
    """Before the first contact (the truth's or the simulation's, the earlier): the simulated ego
    path's ATE and RPE over 1 s against the true path are at most the fused path's (the estimate's
    noise asks accelerations the car does not make, and it follows within delta_S regardless), and
    the fused input raises no 'infeasible' flag, as the true one raises none
    (test_simulate_sample_clips)."""
    clip, run = pipeline_run
    stats = run.read_json("simulate", "stats.json")
    t_end_s = min(crash_facts(clip)["first_contact_t_s"], stats["contact_t_s"] or np.inf)
    t = vehicle_truth(clip)
    truth = {"t_s": t.t_s, "x": t.x, "y": t.y, "yaw": t.yaw, "speed": t.speed}
    fused, simulated = run.read_table("fuse", "trajectory.csv"), run.read_table("simulate", "trajectories.csv")
    ego = (simulated["vehicle"] == run.scene().ego.name) & (simulated["t_s"] >= fused["t_s"][0])
    e_fused = metrics.trajectory_errors(_before(fused, np.ones(len(fused["t_s"]), bool), t_end_s), truth)
    e_sim = metrics.trajectory_errors(_before(simulated, ego, t_end_s), truth)
    assert e_sim.ate_m <= e_fused.ate_m + 0.005 and e_sim.rpe_m <= e_fused.rpe_m + 0.005
    assert stats["infeasible"] == []
    assert stats["segments"]["below_curve_similarity"] == 0


def test_on_the_anchored_fused_inputs_the_simulated_crash_is_the_truths(pipeline_run, request):
    """On the fused inputs, the GPS bias taken out by the survey: first contact within 0.05 s
    between the right two bodies, each vehicle's delta-V within 15 % and PDOF within 15 deg, and a
    second later, by physics alone, each crashed car within 1.0 m of the truth."""
    from pipeline.evaluation.crash import crash_errors

    clip, run = pipeline_run
    if clip.name == "curvy_road":
        request.applymarker(pytest.mark.xfail(strict=True, reason="the sideswipe is missed: the truth's shells graze, the "
                                              "fused ego is 0.26 m off at contact, the outlines part by 0.045 m"))  # fmt: skip
    figures = crash_errors(clip, run)
    assert figures["first_event_bodies_right"] and abs(figures["first_contact_error_s"]) <= 0.05
    for name in crash_facts(clip)["vehicles"]:
        vehicle = figures[name]
        assert abs(vehicle["delta_v_error_pct"]) <= 15.0 and vehicle["pdof_error_deg"] <= 15.0, name
        assert vehicle["position_error_after_m"] <= 1.0, name


def test_a_crash_the_simulation_misses_is_reported_as_a_near_miss_of_the_truths_two_cars(pipeline_run):
    """Where the truth's two cars touch and the simulated ones do not (curvy_road's sideswipe),
    stats.json says how near they came and when; where they touch, they are no near miss."""
    clip, run = pipeline_run
    truth = crash_facts(clip)
    pair = set(truth["vehicles"])
    touched = any(set(c["bodies"]) == pair for c in run.read_json("simulate", "collisions.json"))
    rows = [r for r in run.read_json("simulate", "stats.json")["near_misses"] if set(r["bodies"]) == pair]
    if touched:
        assert rows == []
        return
    (row,) = rows
    assert 0.0 <= row["gap_m"] < 0.3 and abs(row["t_s"] - truth["first_contact_t_s"]) < 0.5
    assert row["input_gap_m"] is not None and abs(row["input_t_s"] - truth["first_contact_t_s"]) < 0.5


def test_a_second_after_contact_each_crashed_car_heads_within_10_deg_of_the_truth(pipeline_run, request):
    from pipeline.evaluation.crash import crash_errors

    clip, run = pipeline_run
    if clip.name == "curvy_road":
        pytest.skip("no contact to head away from: the sideswipe is missed (the strict xfail of the crash test above)")
    if clip.name == "intersection":
        request.applymarker(pytest.mark.xfail(strict=True, reason="the struck ego spins too fast after the side impact "
                                              "(13 deg off here, 20 on the true inputs), and the SUV's skid, loading "
                                              "its front wheels, turns it 12 deg more than the truth's quarter loads"))  # fmt: skip
    figures = crash_errors(clip, run)
    assert all(figures[name]["heading_error_after_deg"] <= 10.0 for name in crash_facts(clip)["vehicles"]), figures


def test_the_fused_ego_speed_at_first_contact_is_within_0_2_m_s_of_the_truth(pipeline_run):
    """The speed at impact decides the crash: no spline, Doppler prior or keyframe interval across
    the impact may slow the fused ego before it (fuse: interpolate.bridges, doppler.speed_profile)."""
    from pipeline.evaluation.crash import crash_errors

    clip, run = pipeline_run
    assert abs(crash_errors(clip, run)["ego_fused_speed_error_at_contact_m_s"]) <= 0.2
