"""Done-when of the simulator: every sample clip's ground-truth ego drive, up to first contact."""
from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.evaluation.ground_truth import vehicle_truth
from stages.simulate.presets import PRESETS
from stages.simulate.simulation import simulate_vehicle

SAMPLE_VIDEOS = Path(__file__).resolve().parents[1] / "sample_videos"
CLIPS = sorted(p.parent for p in SAMPLE_VIDEOS.glob("*/ground_truth.csv"))


@pytest.mark.skipif(not CLIPS, reason="no sample clips with ground_truth.csv yet")
@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: p.name)
def test_servo_follows_the_ego_ground_truth_up_to_first_contact(clip):
    traj = vehicle_truth(clip, until_first_contact=True)
    out = simulate_vehicle(traj, PRESETS["sedan"])
    assert not out.diverged
    assert out.errors.rms_m <= 0.05
    assert out.errors.max_m <= 0.15
    assert out.errors.timing_max_s <= 0.02
    assert out.max_penetration_m <= 0.002
