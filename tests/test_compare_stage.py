"""The compare stage on a GPS-only run (the whole pipeline) and on a tiny video run, and
``reenact view``'s failure on a run without a recording."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np
import pytest
from rerun.chunk import RrdReader

from conftest import assert_clean_failure, build_clip
from pipeline.cli import main
from stages.artifacts import Run, read_frame_times, read_json
from stages.compare import stage as compare
from stages.compare.inputs import read_inputs
from stages.compare.overlay import project_outlines
from stages.geometry import pose, rotation_z

RERUN = Path(sys.executable).with_name("rerun")


@pytest.fixture(scope="module")
def gps_run(tmp_path_factory) -> Path:
    """Every stage of a GPS-only clip, compare last."""
    root = tmp_path_factory.mktemp("gps")
    clip = build_clip(root / "clip", video=False, gps_t_s=np.arange(0, 20.0))
    assert main(["--quiet", "run", str(clip), "--out", str(root / "run")]) == 0
    return root / "run"


@pytest.fixture(scope="module")
def video_run(tmp_path_factory, gps_run) -> Run:
    """A tiny video clip's ingest, with the fuse and simulate outputs of the GPS-only run of the
    same GPS log (the tiny video is too short for SfM), and compare run on them."""
    root = tmp_path_factory.mktemp("video")
    clip = build_clip(root / "clip", gps_t_s=np.arange(0, 20.0))
    assert main(["--quiet", "run", str(clip), "--out", str(root / "run"), "--until", "ingest"]) == 0
    for stage in ("fuse", "simulate"):
        shutil.copytree(gps_run / stage, root / "run" / stage)
    run = Run(root / "run", quiet=True)
    with run.writing("compare"):
        result = compare.run(run, compare.CompareConfig())
        run.write_json("compare", "stats.json", result)
    return run


def rows_per_entity(path: Path) -> dict[str, int]:
    """Rows on the timeline (static rows left out) of every entity of a recording."""
    rows: dict[str, int] = {}
    for line in RrdReader(path).store().summary().splitlines():
        entity, count, static = re.match(r"(\S+)\s+rows=(\d+)\s+static=(\w+)", line).groups()
        rows[entity] = rows.get(entity, 0) + (int(count) if static == "False" else 0)
    return rows


def verify(path: Path) -> None:
    done = subprocess.run([RERUN, "rrd", "verify", path], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_a_gps_only_run_gets_its_recording_and_report(gps_run):
    assert read_json(gps_run / "run.json")["stages"]["compare"]["status"] == "done"
    folder = gps_run / "compare"
    verify(folder / "recording.rrd")
    rows = rows_per_entity(folder / "recording.rrd")
    for entity in ("/world/fused/path", "/world/gps/kept", "/map/fused", "/map/simulated/ego", "/world/simulated/ego/box",
                   "/world/simulated/ego/body/mesh"):
        assert entity in rows
    assert rows["/world/simulated/ego/body"] > 0  # the body moves with the car
    for plot in ("speed/gps", "speed/fused", "speed/simulated_ego", "steer/ego", "torque/ego", "tracking_error/ego"):
        assert rows[f"/plots/{plot}"] > 0, plot
    assert not any(e.startswith("/camera") for e in rows)
    stats = read_json(folder / "stats.json")
    assert stats["video_frames"] == 0 and "no video" in stats["no_video"]
    assert not (folder / "comparison.mp4").exists()
    report = (folder / "report.md").read_text()
    for plot in stats["plots"]:
        assert f"]({plot})" in report and (folder / plot).stat().st_size > 1000


def test_a_crash_shows_its_contact_impulses_and_the_body_deforming(gps_run, tmp_path):
    """A contact event, a near miss and a crushing bumper part put into a copy of the run: the
    recording marks the contact at its time and logs the ego's mesh anew as its part crushes;
    the report lists the contact with its delta-V and PDOF, and the near miss."""
    shutil.copytree(gps_run, tmp_path / "run")
    run = Run(tmp_path / "run", quiet=True)
    t_s = run.read_table("simulate", "trajectories.csv")["t_s"]
    t_hit = float(t_s[len(t_s) // 2])
    event = {"t_first_contact_s": t_hit, "bodies": ["ego", "wall"], "contact_point_enu_m": [1.0, 2.0, 0.5],
             "vehicles": {"ego": {"impulse_ns": [-9000.0, 0.0, 0.0], "delta_v_kmh": 21.6, "pdof_deg": 0.0, "pdof_clock": 12}}}  # fmt: skip
    run.write_json("simulate", "collisions.json", [event])
    stats = run.read_json("simulate", "stats.json")
    near = {"bodies": ["ego", "van"], "t_s": 4.0, "gap_m": 0.12, "input_t_s": 4.1, "input_gap_m": 0.31}
    run.write_json("simulate", "stats.json", {**stats, "near_misses": [near]})
    times = np.linspace(t_hit, t_hit + 0.1, 11)
    run.write_table("simulate", "bumpers.csv", {"vehicle": ["ego"] * 11, "part": ["bumper_front_centre"] * 11, "t_s": times,
                                                 "crush_m": np.linspace(0.0, 0.2, 11), "turn_rad": np.zeros(11)})  # fmt: skip
    with run.writing("compare"):
        compare.run(run, compare.CompareConfig())
    rows = rows_per_entity(run.path("compare", "recording.rrd"))
    assert rows["/world/contacts/0"] == 1 and rows["/world/contacts/0/impulse"] == 1
    assert rows["/world/simulated/ego/body/mesh"] >= 10  # a new mesh every 2 cm of crush (logged from 1 mm)
    report = run.path("compare", "report.md").read_text()
    assert f"| {t_hit:.3f} | ego – wall | ego 21.6 km/h from 0° (12 o'clock) |" in report
    assert "| ego – van | 0.120 | 4.00 | 0.310 at 4.10 s |" in report


def test_a_video_run_records_every_frame_and_writes_the_side_by_side_video(video_run):
    folder = video_run.root / "compare"
    verify(folder / "recording.rrd")
    frames = len(read_frame_times(video_run))
    rows = rows_per_entity(folder / "recording.rrd")
    for entity in ("/camera/real/image", "/camera/real/image/outlines", "/camera/simulated/image"):
        assert rows[entity] == frames, entity
    capture = cv2.VideoCapture(str(folder / "comparison.mp4"))
    decoded = 0
    while capture.read()[0]:
        decoded += 1
    assert decoded == frames == read_json(folder / "stats.json")["video_frames"]
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(30.0, abs=0.01)
    reader = imageio_ffmpeg.read_frames(str(folder / "comparison.mp4"))
    meta = next(reader)
    reader.close()
    assert meta["codec"].startswith("h264") and meta["size"] == (2 * 160, 96)


def test_ffmpeg_is_started_without_python_code_in_the_forked_child():
    """A preexec_fn runs Python between fork and exec, which can hang the child for good in a
    process with threads (imageio-ffmpeg #58): ``stages.render`` turns imageio-ffmpeg's off."""
    from imageio_ffmpeg._utils import _popen_kwargs

    import stages.render  # noqa: F401

    assert _popen_kwargs(prevent_sigint=True)["preexec_fn"] is None


def test_a_vehicle_ahead_is_outlined_where_the_camera_looks(video_run):
    """A vehicle 15 m straight ahead of the ego: its box projects inside the image, around the
    principal point's column and below the horizon."""
    inputs = read_inputs(video_run)
    ego = inputs.vehicles[0]
    t_s = inputs.frame_t_s
    ahead = inputs.fused.world_from_vehicle[0] @ pose(rotation_z(0.0), [15.0, 0.0, 0.0])
    other = replace(ego, name="ahead", t_s=np.array([t_s[0] - 1, t_s[-1] + 1]), xyz=np.tile(ahead[:3, 3], (2, 1)),
                    yaw=np.full(2, np.arctan2(ahead[1, 0], ahead[0, 0])))  # fmt: skip
    outlines = project_outlines(replace(inputs, vehicles=(ego, other)), t_s[:1])[0]
    assert set(outlines) == {"ahead"}
    pixels = np.concatenate(outlines["ahead"])
    assert abs(pixels[:, 0].mean() - inputs.camera.cx) < 10
    assert pixels[:, 1].max() > inputs.camera.cy and (pixels >= 0).all() and (pixels[:, 0] < 160).all()


def test_a_jpeg_quality_out_of_range_is_refused(gps_run, cli):
    assert_clean_failure(cli("--quiet", "stage", "compare", gps_run, "--set", "jpeg_quality=0"), "jpeg_quality")


def test_view_without_a_recording_is_one_clean_line(tmp_path, cli):
    assert_clean_failure(cli("view", tmp_path), str(tmp_path / "compare" / "recording.rrd"))


def _hfield_surface_m(model, xy: np.ndarray) -> np.ndarray:
    """The ground's height under each (x, y), by a ray straight down."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geomid = np.zeros(1, np.int32)
    return np.array([20.0 - mujoco.mj_ray(model, data, np.array([x, y, 20.0]), np.array([0, 0, -1.0]), None, 1, -1, geomid) for x, y in xy])


def test_the_displayed_ground_is_coarser_but_within_its_tolerance_of_the_simulated_one():
    import mujoco

    from stages.compare import simview

    def spec():
        s = mujoco.MjSpec()
        yy, xx = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 241), indexing="ij")
        heights = 0.6 * np.sin(3 * xx) * np.cos(2 * yy) + 0.05 * xx  # a gentle hill, metres
        s.add_hfield(name="ground", nrow=201, ncol=241, size=[120, 100, float(np.ptp(heights)), 1], userdata=heights.ravel().tolist())
        s.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="ground", pos=[0, 0, -3.0])
        return s

    simulated = spec().compile()
    displayed_spec = spec()
    simview._coarse_ground(displayed_spec)
    displayed = displayed_spec.compile()
    xy = np.random.default_rng(1).uniform([-110, -90], [110, 90], (300, 2))
    gap_m = np.abs(_hfield_surface_m(displayed, xy) - _hfield_surface_m(simulated, xy))
    assert displayed.hfield_nrow[0] * displayed.hfield_ncol[0] <= simulated.hfield_nrow[0] * simulated.hfield_ncol[0] / 4
    assert gap_m.max() <= simview.DISPLAY_GROUND_TOLERANCE_M + 0.005  # MuJoCo's triangles vs bilinear
