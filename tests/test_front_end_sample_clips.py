"""ingest, track and sfm on every sample clip, against the clip's ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import sample_clip_dirs
from pipeline.evaluation.ground_truth import camera_truth, vehicle_truth
from pipeline.evaluation.poses import pose_errors
from stages.artifacts import read_keyframe_poses
from stages.track import TrackConfig

pytestmark = pytest.mark.slow  # the front end on every sample clip

CLIPS = sample_clip_dirs()
KNOWN_SFM_FAILURES: dict[str, str] = {}
"""Clips whose SfM is known to miss the accuracy bar, with the reason (a strict xfail)."""


def test_there_are_sample_clips():
    assert len(CLIPS) >= 3


def test_frame_times_match_the_ground_truth(pipeline_run):
    clip, run = pipeline_run
    frames = run.read_table("ingest", "frames.csv")
    truth = camera_truth(clip)
    assert len(frames["t_s"]) == len(truth.t_s)
    assert np.max(np.abs(frames["t_s"] - truth.t_s)) < 1e-3


def test_tracking_keeps_the_feature_count_up_with_mostly_long_tracks(pipeline_run):
    _, run = pipeline_run
    stats = run.read_json("track", "stats.json")
    assert stats["features_mean"] > 0.9 * TrackConfig().max_features
    assert stats["fb_rejected_fraction"] < 0.2
    tracks = run.read_npz("track", "tracks.npz")
    ids, counts = np.unique(tracks["track_id"], return_counts=True)
    observation_track_length = counts[np.searchsorted(ids, tracks["track_id"])]
    assert np.mean(observation_track_length >= 10) > 0.6  # corners dying within frames are the minority


def test_sfm_registers_the_moving_keyframes_in_one_model(pipeline_run):
    _, run = pipeline_run
    stats = run.read_json("sfm", "stats.json")
    assert stats["registered_fraction"] >= 0.95


def test_sfm_poses_match_the_camera_ground_truth(pipeline_run, request):
    clip, run = pipeline_run
    if clip.name in KNOWN_SFM_FAILURES:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_SFM_FAILURES[clip.name], strict=True))
    error = pose_errors(read_keyframe_poses(run), camera_truth(clip).world_from_cam)
    assert error.centre_rms_fraction_of_path <= 0.005
    assert error.rotation_rms_deg <= 0.5


def test_a_standstill_adds_no_keyframes(pipeline_run):
    clip, run = pipeline_run
    ego = vehicle_truth(clip)
    frames = run.read_table("sfm", "poses.csv")["frame"].astype(int)
    still = ego.speed < 1e-6
    # frames strictly inside a standstill (one frame of margin at each end)
    inside = still & np.roll(still, 1) & np.roll(still, -1)
    assert not inside[frames].any()
