"""Stage settings out of range, from scene.yaml's ``stages:`` and from ``reenact stage NAME RUN
--set FIELD=VALUE``: one line naming the file (scene.yaml, or the run's run.json) and the field,
exit 2, and the stage not run."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_clean_failure

NAN, INF = float("nan"), float("inf")

OUT_OF_RANGE = [
    ("ingest", "gps_margin_s", -1.0),
    ("ingest", "gps_margin_s", INF),
    ("ingest", "max_missing_frame_share", 1.5),
    ("ingest", "gps_format", "kml"),
    ("track", "max_features", 0),
    ("track", "grid_cols", 0),
    ("track", "grid_rows", -2),
    ("track", "window_px", 2),
    ("track", "pyramid_levels", -1),
    ("track", "reseed_below", 1.5),
    ("track", "quality_level", 0.0),
    ("track", "fb_threshold_px", 0.0),
    ("track", "survival_memory_frames", 0.5),
    ("track", "min_distance_px", NAN),
    ("sfm", "match_window", 0),
    ("sfm", "init_pair_candidates", 0),
    ("sfm", "threads", 0),
    ("sfm", "seed", -1),
    ("sfm", "min_pair_matches", 4),
    ("sfm", "keyframe_min_overlap", -0.1),
    ("sfm", "init_max_forward_motion", 1.01),
    ("sfm", "init_min_tri_angle_deg", 180.0),
    ("sfm", "min_tri_angle_deg", 0.0),
    ("sfm", "max_reprojection_error_px", 0.0),
    ("sfm", "mapper", "hierarchical"),
    ("fuse", "gps_uere_m", 0.0),
    ("fuse", "huber_k", NAN),
    ("fuse", "min_sfm_coverage", 2.0),
    ("fuse", "road_depression_deg", [40.0, 6.0]),
    ("fuse", "road_max_tilt_deg", 90.0),
    ("fuse", "road_min_points", 2),
    ("fuse", "max_rounds", 0),
    ("fuse", "time_step_s", 0.0),
    ("fuse", "time_step_s", 10.0),  # fewer than five offsets in the +-5 s search
    ("fuse", "time_step_s", 1e-6),  # ten million offsets
    ("fuse", "standstill_min_s", -0.5),
    ("simulate", "timestep_s", 0.0),
    ("simulate", "timestep_s", 0.1),
    ("simulate", "control_rate_hz", 0.0),
    ("simulate", "control_rate_hz", 1000.0),  # faster than the 2 ms physics step
    ("simulate", "lookahead_s", 0.0),
    ("simulate", "lookahead_frames", 0),
    ("simulate", "max_duration_s", 0.0),
    ("simulate", "max_samples", 0),
    ("simulate", "controller", "mpc"),
]
NESTED = [
    ("simulate", "lead_in", "accel_m_s2", 0.0),
    ("simulate", "lead_in", "settle_s", -1.0),
    ("simulate", "lead_in", "initial_speed_m_s", INF),
    ("simulate", "servo", "position_gain_1_s2", -25.0),
    ("simulate", "servo", "min_lookahead_m", 0.0),
    ("simulate", "stanley", "soft_speed_m_s", 0.0),
    ("simulate", "stanley", "cross_track_gain", NAN),
]


def ingest(cli, clip: Path, out: Path):
    return cli("--quiet", "run", clip, "--out", out, "--until", "ingest")


# -- scene.yaml stages: -----------------------------------------------------------------------
@pytest.mark.parametrize("stage, field, value", OUT_OF_RANGE, ids=lambda v: str(v))
def test_a_scene_setting_out_of_range(cli, make_clip, tmp_path, stage, field, value):
    clip = make_clip(scene_extra={"stages": {stage: {field: value}}})
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), "scene.yaml", f"field '{stage}.{field}'")
    assert not out.exists()  # refused before any stage ran


@pytest.mark.parametrize("stage, group, field, value", NESTED, ids=lambda v: str(v))
def test_a_nested_scene_setting_out_of_range(cli, make_clip, tmp_path, stage, group, field, value):
    clip = make_clip(scene_extra={"stages": {stage: {group: {field: value}}}})
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), "scene.yaml", f"field '{stage}.{group}.{field}'")
    assert not out.exists()


def test_unknown_stage_setting_is_named(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"stages": {"ingest": {"gps_margin": 3}}})
    assert_clean_failure(ingest(cli, clip, tmp_path / "out"), "field 'ingest.gps_margin'", "unknown field")


def test_a_cross_field_problem_says_why(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"stages": {"simulate": {"timestep_s": 0.01, "control_rate_hz": 200}}})
    result = ingest(cli, clip, tmp_path / "out")
    assert_clean_failure(result, "field 'simulate.control_rate_hz'", "faster than the physics steps (100 Hz)")


def test_settings_within_range_are_accepted(cli, make_clip, tmp_path):
    settings = {
        "ingest": {"gps_margin_s": 0.0, "max_missing_frame_share": 1.0},
        "simulate": {"timestep_s": 0.05, "control_rate_hz": 20.0},
    }
    assert ingest(cli, make_clip(scene_extra={"stages": settings}), tmp_path / "out").code == 0


# -- reenact stage NAME RUN --set FIELD=VALUE -------------------------------------------------
@pytest.fixture
def ingested(cli, make_clip, tmp_path) -> Path:
    out = tmp_path / "run"
    assert ingest(cli, make_clip(), out).code == 0
    return out


@pytest.mark.parametrize(
    "stage, field, value",
    [
        ("ingest", "gps_margin_s", "-1"),
        ("ingest", "gps_margin_s", "nan"),
        ("ingest", "max_missing_frame_share", "2"),
        ("track", "window_px", "1"),
        ("track", "max_features", "0"),
        ("sfm", "threads", "0"),
        ("sfm", "match_window", "0"),
        ("sfm", "min_tri_angle_deg", "200"),
        ("fuse", "max_rounds", "0"),
        ("fuse", "min_sfm_coverage", "-0.1"),
        ("simulate", "timestep_s", "0"),
        ("simulate", "control_rate_hz", "inf"),
        ("simulate", "lookahead_frames", "0"),
        ("simulate", "max_samples", "0"),
        ("simulate", "max_duration_s", "-600"),
    ],
)
def test_a_set_override_out_of_range(cli, ingested, stage, field, value):
    before = (ingested / "run.json").read_text()
    result = cli("--quiet", "stage", stage, ingested, "--set", f"{field}={value}")
    assert_clean_failure(result, "run.json", f"field '{field}'")
    assert (ingested / "run.json").read_text() == before  # the override is not recorded
    if stage != "ingest":
        assert not (ingested / stage).exists()


def test_a_set_override_in_range_is_recorded(cli, ingested):
    assert cli("--quiet", "stage", "ingest", ingested, "--set", "max_missing_frame_share=0.2").code == 0
    assert json.loads((ingested / "run.json").read_text())["config"]["ingest"]["max_missing_frame_share"] == 0.2


def test_a_set_without_a_value(cli, ingested):
    assert_clean_failure(cli("stage", "ingest", ingested, "--set", "gps_margin_s"), "--set expects FIELD=VALUE")


def test_stage_on_a_folder_that_is_no_run(cli, tmp_path):
    assert_clean_failure(cli("--quiet", "stage", "ingest", tmp_path / "empty"), "scene.json", "reenact run")


@pytest.mark.parametrize("args", [["run", ".", "--until", "nosuch"], ["stage", "nosuch", "."]])
def test_unknown_stage_names(cli, args):
    assert_clean_failure(cli("--quiet", *args), "unknown stage 'nosuch'")


@pytest.mark.parametrize("stage, group, field, value", NESTED, ids=lambda v: str(v))
def test_a_nested_set_override_out_of_range(cli, ingested, stage, group, field, value):
    result = cli("--quiet", "stage", stage, ingested, "--set", f"{group}.{field}={value}")
    assert_clean_failure(result, "run.json", f"field '{group}.{field}'")


def test_a_nested_set_override_reaches_its_field(cli, make_clip, tmp_path):
    out = tmp_path / "run"
    assert cli("--quiet", "run", make_clip(video=False, gps_t_s=np.arange(0.0, 10.0)), "--out", out).code == 0
    result = cli("--quiet", "stage", "simulate", out, "--set", "servo.position_gain_1_s2=30", "--set", "lead_in.settle_s=0.5")
    assert result.code == 0, result.lines
    recorded = json.loads((out / "run.json").read_text())["config"]["simulate"]
    assert recorded["servo"]["position_gain_1_s2"] == 30.0
    assert recorded["servo"]["damping_gain_1_s"] == 7.5  # the other gains keep their values
    assert recorded["lead_in"]["settle_s"] == 0.5


def test_a_nested_set_of_an_unknown_field(cli, ingested):
    assert_clean_failure(cli("--quiet", "stage", "simulate", ingested, "--set", "servo.gain=3"), "field 'servo.gain'", "unknown field")
