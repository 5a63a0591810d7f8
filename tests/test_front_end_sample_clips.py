"""ingest, track and sfm on every sample clip, against the clip's ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from conftest import sample_clip_dirs
from pipeline.registry import BY_NAME
from pipeline.runner import prepare_run, run_stage
from stages.ground_truth import camera_truth, vehicle_truth
from stages.sfm import pose_errors

CLIPS = sample_clip_dirs()


@pytest.fixture(scope="module", params=CLIPS, ids=[c.name for c in CLIPS])
def front_end(request, tmp_path_factory):
    """One run per clip through ingest, track and sfm (default config)."""
    clip = request.param
    run = prepare_run(clip, tmp_path_factory.mktemp(clip.name), quiet=True)
    for name in ("ingest", "track", "sfm"):
        run_stage(run, BY_NAME[name], BY_NAME[name].config(), False, lambda line: None)
    return clip, run


def test_there_are_sample_clips():
    assert len(CLIPS) >= 3


def test_frame_times_match_the_ground_truth(front_end):
    clip, run = front_end
    frames = run.read_table("ingest", "frames.csv")
    truth = camera_truth(clip)
    assert len(frames["t_s"]) == len(truth.t_s)
    assert np.max(np.abs(frames["t_s"] - truth.t_s)) < 1e-3


def test_tracking_keeps_many_long_consistent_tracks(front_end):
    _, run = front_end
    stats = run.read_json("track", "stats.json")
    assert stats["features_mean"] > 600
    assert stats["mean_track_length_frames"] > 10
    assert stats["fb_rejected_fraction"] < 0.2


def test_sfm_registers_the_moving_keyframes_in_one_model(front_end):
    _, run = front_end
    stats = run.read_json("sfm", "stats.json")
    assert stats["registered_fraction"] >= 0.95


def test_sfm_poses_match_the_camera_ground_truth(front_end):
    clip, run = front_end
    error = pose_errors(run.read_table("sfm", "poses.csv"), camera_truth(clip).world_from_cam)
    assert error.centre_rms_fraction_of_path <= 0.005
    assert error.rotation_rms_deg <= 0.5


def test_a_standstill_adds_no_keyframes(front_end):
    clip, run = front_end
    ego = vehicle_truth(clip)
    frames = run.read_table("sfm", "poses.csv")["frame"].astype(int)
    still = ego.speed < 1e-6
    # frames strictly inside a standstill (one frame of margin at each end)
    inside = still & np.roll(still, 1) & np.roll(still, -1)
    assert not inside[frames].any()
