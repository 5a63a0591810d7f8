"""ingest on every sample clip: the GPS comes back as the generator's truth plus its own noise."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import sample_clip_dirs
from pipeline.registry import BY_NAME
from pipeline.runner import prepare_run, run_stage
from stages.gps import read_gps
from pipeline.evaluation.ground_truth import gps_truth

CLIPS = sample_clip_dirs()
NMEA_RESOLUTION_M = 0.02  # 1e-5 arc-minutes of latitude is 1.9 cm


@pytest.fixture(scope="module", params=CLIPS, ids=[c.name for c in CLIPS])
def ingested(request, tmp_path_factory):
    clip = request.param
    run = prepare_run(clip, tmp_path_factory.mktemp(clip.name), quiet=True)
    run_stage(run, BY_NAME["ingest"], BY_NAME["ingest"].config(), False, lambda line: None)
    return clip, run


def test_gps_in_the_ground_truth_frame_is_the_truth_plus_the_added_error(ingested):
    clip, run = ingested
    gps, truth = run.read_table("ingest", "gps.csv"), gps_truth(clip)
    index = np.abs(truth["t_s"][None, :] - gps["t_s"][:, None]).argmin(axis=1)
    assert np.allclose(truth["t_s"][index], gps["t_s"], atol=1e-3)
    for axis in "enu":
        recovered_error = gps[axis] - truth[f"{axis}_true"][index]
        assert np.max(np.abs(recovered_error - truth[f"{axis}_err"][index])) < NMEA_RESOLUTION_M


def test_every_fix_and_fault_is_accounted_for(ingested):
    clip, run = ingested
    stats = run.read_json("ingest", "stats.json")
    generator = json.loads((clip / "generator.json").read_text())
    assert stats["gps_fixes"] + stats["gps_outside_video"] == generator["gps_fixes"]
    assert stats["gps_faults"]["bad_checksum"] == generator["corrupted_sentences"]
    assert stats["time_sync"] == "video_start_utc"
    assert stats["frames"] == generator["frames"]


@pytest.mark.parametrize("clip", CLIPS, ids=[c.name for c in CLIPS])
def test_every_gps_file_of_a_clip_gives_the_same_fixes(clip):
    logs = [read_gps(clip / name) for name in json.loads((clip / "generator.json").read_text())["gps_files"]]
    reference = logs[0].fixes
    for log in logs[1:]:
        assert np.allclose(log.fixes.utc_s, reference.utc_s, atol=1e-3)
        metres_per_deg = 111_320.0
        assert np.max(np.abs(log.fixes.lat - reference.lat)) * metres_per_deg < NMEA_RESOLUTION_M
        assert np.max(np.abs(log.fixes.lon - reference.lon) * np.cos(np.radians(reference.lat))) * metres_per_deg < NMEA_RESOLUTION_M
        assert np.allclose(log.fixes.alt, reference.alt, atol=0.01)
        assert np.allclose(log.fixes.hdop, reference.hdop, atol=0.01)


def test_the_formats_are_all_exercised_by_the_sample_clips():
    files = {name.rsplit(".", 1)[1] for clip in CLIPS for name in json.loads((clip / "generator.json").read_text())["gps_files"]}
    assert files == {"nmea", "gpx", "csv"}
