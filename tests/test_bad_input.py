"""Bad input: one line naming the file and the problem, a non-zero exit, no traceback, and no
artifact left behind that looks complete. Recoverable faults are survived and counted."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import VIDEO_START, nmea_epoch, write_nmea


def reenact(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.cli", "--quiet", *map(str, args)], capture_output=True, text=True, timeout=120
    )


def assert_clean_failure(result, *fragments: str) -> str:
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert result.returncode != 0
    assert len(lines) == 1, lines
    assert "Traceback" not in result.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def assert_no_ingest_artifacts(out: Path):
    assert not (out / "ingest").exists()
    assert not list(out.glob(".ingest*"))
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["stages"]["ingest"]["status"] == "failed"


def edit_scene(clip: Path, **fields):
    scene = yaml.safe_load((clip / "scene.yaml").read_text())
    scene.update(fields)
    (clip / "scene.yaml").write_text(yaml.safe_dump(scene))


def test_missing_clip_folder(tmp_path):
    assert_clean_failure(reenact("run", tmp_path / "nowhere"), "nowhere", "no such scene file")


def test_missing_video_file_is_named(make_clip, tmp_path):
    clip = make_clip()
    (clip / "video.mp4").unlink()
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "scene.yaml", "field 'video'", "no such file")


def test_zero_length_video(make_clip, tmp_path):
    clip = make_clip()
    (clip / "video.mp4").write_bytes(b"")
    out = tmp_path / "out"
    assert_clean_failure(reenact("run", clip, "--out", out, "--until", "ingest"), "video.mp4", "zero-length")
    assert_no_ingest_artifacts(out)


def test_unreadable_video(make_clip, tmp_path):
    clip = make_clip()
    (clip / "video.mp4").write_bytes(np.random.default_rng(1).bytes(20000))
    out = tmp_path / "out"
    assert_clean_failure(reenact("run", clip, "--out", out, "--until", "ingest"), "video.mp4")
    assert_no_ingest_artifacts(out)


def test_bad_checksums_are_skipped_and_counted(make_clip, tmp_path):
    good = nmea_epoch(VIDEO_START, 47.3769, 8.5417, 408.0)
    corrupted = [line[:-2] + ("00" if line[-2:] != "00" else "11") for line in good]
    clip = make_clip()
    with (clip / "gps.nmea").open("a") as f:
        f.write("\n".join(corrupted + ["$GPGGA,garbage"]) + "\n")
    out = tmp_path / "out"
    assert reenact("run", clip, "--out", out, "--until", "ingest").returncode == 0
    stats = json.loads((out / "ingest" / "stats.json").read_text())
    assert stats["gps_faults"]["bad_checksum"] == 3  # two corrupted sentences and one without a checksum
    assert stats["gps_fixes"] == 6


def test_nmea_without_a_valid_fix(make_clip, tmp_path):
    lines = nmea_epoch(VIDEO_START, 47.3769, 8.5417, 408.0, quality=0) + ["$GPGSV,1,1,00*79"]
    clip = make_clip(gps_lines=lines)
    out = tmp_path / "out"
    assert_clean_failure(reenact("run", clip, "--out", out, "--until", "ingest"), "gps.nmea", "no valid GPS fix")
    assert_no_ingest_artifacts(out)


def test_a_single_fix_is_not_enough(make_clip, tmp_path):
    clip = make_clip(gps_t_s=[0.2])
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "gps.nmea", "need at least two")


def test_gps_that_does_not_overlap_the_video(make_clip, tmp_path):
    clip = make_clip(gps_t_s=np.arange(100.0, 110.0))
    line = assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "gps.nmea", "does not overlap")
    assert "100.0..109.0 s" in line


def test_out_of_order_and_duplicated_fixes_are_sorted_and_dropped(make_clip, tmp_path):
    t_s = np.array([0.0, 0.5, 0.5, 0.25, 0.75, 1.0])
    clip = make_clip()
    write_nmea(clip / "gps.nmea", t_s, 4 * t_s, 0 * t_s)
    out = tmp_path / "out"
    assert reenact("run", clip, "--out", out, "--until", "ingest").returncode == 0
    stats = json.loads((out / "ingest" / "stats.json").read_text())
    assert stats["gps_faults"]["duplicate_time"] == 1
    assert stats["gps_faults"]["out_of_order"] == 1
    gps = np.genfromtxt(out / "ingest" / "gps.csv", delimiter=",", names=True)
    assert np.all(np.diff(gps["t_s"]) > 0)
    assert np.allclose(gps["e"], 4 * gps["t_s"], atol=0.03)


def test_unknown_scene_field_is_named(make_clip, tmp_path):
    clip = make_clip(scene_extra={"vidoe": "video.mp4"})
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "scene.yaml", "field 'vidoe'", "unknown field")


def test_wrong_type_in_a_scene_field_is_named(make_clip, tmp_path):
    clip = make_clip(scene_extra={"time_offset_s": "soon"})
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "scene.yaml", "field 'time_offset_s'")


def test_a_start_time_without_a_time_zone_is_named(make_clip, tmp_path):
    clip = make_clip(scene_extra={"video_start_utc": "2026-05-14T09:30:00"})
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out"), "scene.yaml", "field 'video_start_utc'", "time zone")


def test_unknown_stage_setting_is_named(make_clip, tmp_path):
    clip = make_clip(scene_extra={"stages": {"ingest": {"gps_margin": 3}}})
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "field 'ingest.gps_margin'", "unknown field")


def test_a_path_escaping_the_scene_folder(make_clip, tmp_path):
    clip = make_clip()
    (tmp_path / "outside.nmea").write_text((clip / "gps.nmea").read_text())
    edit_scene(clip, gps="../outside.nmea")
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "scene.yaml", "escapes the scene's folder")


def test_camera_resolution_must_match_the_video(make_clip, tmp_path):
    clip = make_clip(camera_extra={"width": 640, "height": 360})
    out = tmp_path / "out"
    assert_clean_failure(reenact("run", clip, "--out", out, "--until", "ingest"), "camera.yaml", "640x360", "160x96")
    assert_no_ingest_artifacts(out)


def test_camera_field_problems_are_named(make_clip, tmp_path):
    clip = make_clip(camera_extra={"distortion": [0.1, 0.2]})
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "camera.yaml", "distortion has 2 values")


def test_invalid_yaml_names_the_line(make_clip, tmp_path):
    clip = make_clip()
    (clip / "scene.yaml").write_text("name: x\nvideo: [unclosed\n")
    assert_clean_failure(reenact("run", clip, "--out", tmp_path / "out", "--until", "ingest"), "scene.yaml", "not valid YAML at line")


def test_stage_on_a_folder_that_is_no_run(tmp_path):
    assert_clean_failure(reenact("stage", "ingest", tmp_path / "empty"), "scene.json", "reenact run")


@pytest.mark.parametrize("args", [["run", ".", "--until", "nosuch"], ["stage", "nosuch", "."]])
def test_unknown_stage_names(args):
    assert_clean_failure(reenact(*args), "unknown stage 'nosuch'")
