"""Bad videos and trajectory files. A video that decodes fewer frames than it declares is counted,
and refused past a share; a trajectory with values that are not finite, far outside the scene,
too short, or too long to simulate is refused with one line naming the file (and column)."""
from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import ORIGIN, VIDEO_START, assert_clean_failure
from stages.trajectory import read_trajectory

GPS_ONLY_T_S = np.arange(0.0, 20.0)


def ingest(cli, clip: Path, out: Path):
    return cli("--quiet", "run", clip, "--out", out, "--until", "ingest")


def assert_ingest_failed(out: Path) -> None:
    """Nothing of the failed ingest left that looks complete, and the manifest says it failed."""
    assert not (out / "ingest").exists()
    assert not list(out.glob(".ingest*"))
    assert json.loads((out / "run.json").read_text())["stages"]["ingest"]["status"] == "failed"


# -- video ------------------------------------------------------------------------------------
def write_mjpg_avi(path: Path, frames: int = 30, size=(160, 96)) -> Path:
    """An AVI of JPEG frames: cut short, it still decodes up to the cut (a cut mp4 does not open)."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, size)
    texture = np.random.default_rng(0).integers(0, 255, (size[1], size[0] * 4, 3), dtype=np.uint8)
    for i in range(frames):
        writer.write(np.ascontiguousarray(texture[:, 2 * i : 2 * i + size[0]]))
    writer.release()
    return path


def avi_clip(make_clip, keep_share: float = 1.0, **kwargs) -> Path:
    """A clip whose video is an MJPG AVI of 30 frames, its bytes cut to ``keep_share``."""
    clip = make_clip(**kwargs)
    (clip / "video.mp4").unlink()
    video = write_mjpg_avi(clip / "video.avi")
    data = video.read_bytes()
    video.write_bytes(data[: int(len(data) * keep_share)])
    scene = (clip / "scene.yaml").read_text().replace("video: video.mp4", "video: video.avi")
    (clip / "scene.yaml").write_text(scene)
    return clip


def ingest_stats(out: Path) -> dict:
    return json.loads((out / "ingest" / "stats.json").read_text())


def test_a_truncated_video_is_refused(cli, make_clip, tmp_path):
    out = tmp_path / "out"
    result = ingest(cli, avi_clip(make_clip, 0.6), out)
    assert_clean_failure(result, "video.avi", "only 18 of the 30 frames", "max_missing_frame_share = 0.05")
    assert_ingest_failed(out)


def test_a_truncated_video_within_the_share_is_counted(cli, make_clip, tmp_path):
    clip = avi_clip(make_clip, 0.6, scene_extra={"stages": {"ingest": {"max_missing_frame_share": 0.5}}})
    out = tmp_path / "out"
    assert ingest(cli, clip, out).code == 0
    stats = ingest_stats(out)
    assert (stats["frames"], stats["frames_declared"], stats["frames_missing"]) == (18, 30, 12)
    assert stats["warnings"] == ["video.avi: only 18 of the 30 frames its container declares decode"]


def test_a_whole_video_has_nothing_missing(cli, make_clip, tmp_path):
    out = tmp_path / "out"
    assert ingest(cli, avi_clip(make_clip), out).code == 0
    stats = ingest_stats(out)
    assert (stats["frames"], stats["frames_declared"], stats["frames_missing"], stats["warnings"]) == (30, 30, 0, [])


def test_a_truncated_mp4_does_not_open(cli, make_clip, tmp_path):
    clip = make_clip()
    data = (clip / "video.mp4").read_bytes()
    (clip / "video.mp4").write_bytes(data[: int(len(data) * 0.6)])  # its index (moov) is at the end
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), "video.mp4", "not a video OpenCV can read")
    assert_ingest_failed(out)


def test_zero_length_video(cli, make_clip, tmp_path):
    clip = make_clip()
    (clip / "video.mp4").write_bytes(b"")
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), "video.mp4", "zero-length")
    assert_ingest_failed(out)


def test_unreadable_video(cli, make_clip, tmp_path):
    clip = make_clip()
    (clip / "video.mp4").write_bytes(np.random.default_rng(1).bytes(20000))
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), "video.mp4")
    assert_ingest_failed(out)


# -- trajectory files of the scene's vehicles -------------------------------------------------
def csv_text(header: str, *rows: str) -> str:
    return "\n".join([header, *rows]) + "\n"


GOOD_ROWS = ("0,0,0", "1,5,0", "2,10,0")


@pytest.mark.parametrize(
    "text, fragments",
    [
        pytest.param(csv_text("t_s,x,y", "0,0,0", "1,inf,0"), ("column 'x'", "inf", "data row 2"), id="x_inf"),
        pytest.param(csv_text("t_s,x,y", "0,0,0", "1,0,1e300"), ("column 'y'", "1e+300"), id="y_1e300"),
        pytest.param(csv_text("t_s,x,y", "0,0,0", "1,2e6,0"), ("column 'x'", "within 1e+06 m"), id="x_2000_km"),
        pytest.param(csv_text("t_s,x,y,z", "0,0,0,0", "1,5,0,2e4"), ("column 'z'", "20000"), id="z_20_km"),
        pytest.param(csv_text("t_s,x,y", "0,0,0", "inf,5,0"), ("column 't_s'", "inf"), id="t_inf"),
        pytest.param(csv_text("t_s,x,y", "0,0,0", "nan,5,0"), ("column 't_s'", "empty"), id="t_nan"),
        pytest.param(csv_text("t_s,x,y,yaw", "0,0,0,0", "1,5,0,-inf"), ("column 'yaw'",), id="yaw_inf"),
        pytest.param(csv_text("t_s,x,y,speed", "0,0,0,5", "1,5,0,inf"), ("column 'speed'",), id="speed_inf"),
        pytest.param(csv_text("t_s,x,y,z", "0,0,0,low", "1,5,0,high"), ("column 'z'", "non-numeric"), id="z_text"),
        pytest.param(csv_text("t_s,x,y", "0,0,0"), ("fewer than two samples",), id="one_row"),
        pytest.param(csv_text("t_s,x,y", "0,0,0", "0,5,0"), ("not strictly increasing",), id="t_repeats"),
        pytest.param(csv_text("t_s,x", "0,0", "1,5"), ("missing column(s) ['y']",), id="no_y"),
        pytest.param("", ("not a readable CSV table",), id="empty_file"),
    ],
)
def test_a_bad_vehicle_trajectory_is_refused_at_scene_load(cli, make_clip, tmp_path, text, fragments):
    clip = make_clip(scene_extra={"vehicles": [{"name": "crossing", "trajectory": "crossing.csv"}]})
    (clip / "crossing.csv").write_text(text)
    out = tmp_path / "out"
    assert_clean_failure(ingest(cli, clip, out), "crossing.csv", *fragments)
    assert not out.exists()


def gpx_track(t_s, lat, lon, ele=None) -> str:
    points = "".join(
        f'<trkpt lat="{la:.9f}" lon="{lo:.9f}">{"" if ele is None else f"<ele>{ele}</ele>"}'
        f"<time>{(VIDEO_START + dt.timedelta(seconds=float(t))).strftime('%Y-%m-%dT%H:%M:%SZ')}</time></trkpt>"
        for t, la, lo in zip(t_s, lat, lon)
    )
    return f'<?xml version="1.0"?><gpx version="1.1" creator="test"><trk><trkseg>{points}</trkseg></trk></gpx>'


def drive_gpx(path: Path, seconds: float = 6.0, ele=None, east_m: float = 0.0) -> Path:
    t = np.arange(0.0, seconds)
    lat, lon, _ = ORIGIN.to_geodetic(east_m + 5.0 * t, np.zeros_like(t), np.zeros_like(t))
    path.write_text(gpx_track(t, lat, lon, ele))
    return path


def test_a_gpx_trajectory_with_a_single_point_is_refused(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"vehicles": [{"name": "crossing", "trajectory": "crossing.gpx"}]})
    drive_gpx(clip / "crossing.gpx", seconds=1.0)
    assert_clean_failure(ingest(cli, clip, tmp_path / "out"), "crossing.gpx", "need at least two")


def test_a_gpx_trajectory_far_from_the_scene_is_refused(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"vehicles": [{"name": "crossing", "trajectory": "crossing.gpx"}]})
    drive_gpx(clip / "crossing.gpx", east_m=3e6)
    assert_clean_failure(ingest(cli, clip, tmp_path / "out"), "crossing.gpx", "ENU x", "track point 1")


def test_a_gpx_trajectory_without_elevation_lies_at_the_origin_s_height(tmp_path):
    traj = read_trajectory(drive_gpx(tmp_path / "drive.gpx"))
    assert np.isfinite(traj.z).all() and np.allclose(traj.z, 0.0, atol=0.01)
    assert np.allclose(traj.x, 5.0 * traj.t_s, atol=0.01)


def test_a_gpx_vehicle_trajectory_without_elevation_is_accepted(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"vehicles": [{"name": "crossing", "trajectory": "crossing.gpx"}]})
    drive_gpx(clip / "crossing.gpx")
    assert ingest(cli, clip, tmp_path / "out").code == 0


# -- the simulator's input --------------------------------------------------------------------
@pytest.fixture
def fused(cli, make_clip, tmp_path) -> Path:
    """A GPS-only run through fuse, ready for ``reenact stage simulate``."""
    out = tmp_path / "run"
    result = cli("--quiet", "run", make_clip(video=False, gps_t_s=GPS_ONLY_T_S), "--out", out, "--until", "fuse")
    assert result.code == 0, result.lines
    return out


def simulate(cli, run: Path, *settings: str):
    return cli("--quiet", "stage", "simulate", run, *(a for s in settings for a in ("--set", s)))


def write_csv(path: Path, t_s: np.ndarray, speed_m_s: float = 5.0) -> Path:
    path.write_text(csv_text("t_s,x,y", *(f"{t},{speed_m_s * t},0" for t in t_s)))
    return path


@pytest.mark.parametrize(
    "t_s",
    [
        pytest.param(np.arange(0.0, 20000.0, 100.0), id="milliseconds"),
        pytest.param(np.array([0.0, 43200.0, 86400.0]), id="a_day_in_three_rows"),
        pytest.param(np.arange(0.0, 700.0), id="700_s"),
    ],
)
def test_a_trajectory_too_long_to_simulate_is_refused(cli, fused, tmp_path, t_s):
    traj = write_csv(tmp_path / "drive.csv", t_s, speed_m_s=0.005)
    result = simulate(cli, fused, f"trajectory={traj}")
    assert_clean_failure(result, "drive.csv", "simulate.max_duration_s = 600 s", "is t_s in seconds")
    assert not (fused / "simulate").exists()


def test_max_duration_s_bounds_the_simulated_time(cli, fused, tmp_path):
    traj = write_csv(tmp_path / "drive.csv", np.arange(0.0, 10.0, 0.1))
    result = simulate(cli, fused, f"trajectory={traj}", "max_duration_s=5")
    assert_clean_failure(result, "drive.csv", "max_duration_s = 5 s")


def test_max_samples_bounds_the_input(cli, fused, tmp_path):
    traj = write_csv(tmp_path / "drive.csv", np.arange(0.0, 10.0, 0.1))
    result = simulate(cli, fused, f"trajectory={traj}", "max_samples=50")
    assert_clean_failure(result, "drive.csv", "100 samples", "max_samples = 50")


@pytest.mark.parametrize("row, column", [("1,inf,0", "x"), ("1,0,-1e300", "y")])
def test_a_simulator_input_with_values_out_of_range(cli, fused, tmp_path, row, column):
    (tmp_path / "drive.csv").write_text(csv_text("t_s,x,y", "0,0,0", row, "2,10,0"))
    result = simulate(cli, fused, f"trajectory={tmp_path / 'drive.csv'}")
    assert_clean_failure(result, "drive.csv", f"column '{column}'")
    assert not (fused / "simulate").exists()


def test_a_gpx_without_elevation_drives_the_simulator(cli, fused, tmp_path):
    result = simulate(cli, fused, f"trajectory={drive_gpx(tmp_path / 'drive.gpx')}")
    assert result.code == 0, result.lines
    stats = json.loads((fused / "simulate" / "stats.json").read_text())
    assert stats["rms_error_m"] < 0.1


def test_a_gpx_log_without_elevation_runs_gps_only_to_the_simulation(cli, make_clip, tmp_path):
    clip = make_clip(video=False, gps_t_s=[0.0, 1.0], scene_extra={"gps": "gps.gpx"})
    drive_gpx(clip / "gps.gpx", seconds=20.0)
    out = tmp_path / "run"
    result = cli("--quiet", "run", clip, "--out", out)
    assert result.code == 0, result.lines
    assert json.loads((out / "simulate" / "stats.json").read_text())["rms_error_m"] < 0.1
