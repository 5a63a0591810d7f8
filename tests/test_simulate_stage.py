"""The simulate stage on a run folder: inputs from fuse or the command line, artifacts on disk."""
from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from stages.artifacts import Run, read_table, write_table
from stages.errors import InputError
from stages.simulate import synthetic
from stages.simulate.stage import SimulateConfig, run as simulate


def _write_fused(run: Run, traj) -> None:
    n = len(traj)
    write_table(run.path("fuse", "trajectory.csv"), {
        "t_s": traj.t_s, "x": traj.x, "y": traj.y, "z": traj.z, "yaw": traj.yaw, "pitch": np.zeros(n),
        "roll": np.zeros(n), "speed": traj.speed, "sigma_xy": np.full(n, 0.1),
    })  # fmt: skip


@pytest.fixture
def fused_run(tmp_path):
    run = Run(tmp_path / "run")
    _write_fused(run, synthetic.circle(25.0, 8.0, 3.0))
    return run


def test_drives_the_fused_trajectory_and_writes_its_artifacts(fused_run):
    with fused_run.writing("simulate"):
        result = simulate(fused_run, SimulateConfig())
    table = read_table(fused_run.path("simulate", "trajectories.csv"))
    assert list(table) == ["vehicle", "t_s", "x", "y", "z", "yaw", "speed", "steer", "torque"]
    assert set(table["vehicle"]) == {"ego"}
    assert table["t_s"][0] < 0.0 <= table["t_s"][-1]  # lead-in first, then the input's span
    assert result.preset == "sedan" and result.controller == "pd_servo"
    assert result.rms_error_m < 0.05 and result.max_penetration_m < 0.002
    assert result.ground == "plane" and result.infeasible == [] and not result.diverged
    json.dumps(result.__dict__)  # stats.json is written from it


def test_scene_xml_opens_on_its_own(fused_run):
    with fused_run.writing("simulate"):
        simulate(fused_run, SimulateConfig())
    model = mujoco.MjModel.from_xml_path(str(fused_run.path("simulate", "scene.xml")))
    steer = model.joint("ego/fl_steer")
    assert steer.range[1] == pytest.approx(0.60)  # radians, not degrees
    assert model.nu == 4  # two steering servos and two drive motors


def test_a_csv_given_on_the_command_line_replaces_the_fused_one(tmp_path):
    run = Run(tmp_path / "run")
    traj = synthetic.straight(6.0, 2.0)
    write_table(tmp_path / "drive.csv", {"t_s": traj.t_s, "x": traj.x + 100.0, "y": traj.y})  # no yaw, speed
    with run.writing("simulate"):
        result = simulate(run, SimulateConfig(trajectory=tmp_path / "drive.csv", controller="stanley"))
    table = read_table(run.path("simulate", "trajectories.csv"))
    assert table["x"][-1] == pytest.approx(112.0, abs=0.05)
    assert result.controller == "stanley" and result.rms_error_m < 0.05


def test_lookahead_in_frames_is_that_many_input_intervals(fused_run):
    with fused_run.writing("simulate"):
        result = simulate(fused_run, SimulateConfig(lookahead_frames=3))
    assert result.lookahead_s == pytest.approx(0.1)


def test_a_missing_fused_trajectory_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="fuse"):
        simulate(Run(tmp_path / "empty"), SimulateConfig())


def test_unknown_config_fields_are_rejected():
    with pytest.raises(Exception, match="look_ahead"):
        SimulateConfig(look_ahead=3)


def test_a_gpx_track_is_driven_in_the_runs_enu_frame(tmp_path):
    from stages.geodesy import EnuFrame

    frame = EnuFrame(47.3769, 8.5417, 408.0)
    traj = synthetic.circle(40.0, 8.0, 6.0)
    keep = slice(None, None, 15)  # a fix every 0.5 s, as a phone logs it
    lat, lon, alt = frame.to_geodetic(traj.x[keep], traj.y[keep], np.zeros_like(traj.x[keep]))
    points = "".join(
        f'<trkpt lat="{la:.9f}" lon="{lo:.9f}"><ele>{al:.3f}</ele><time>2026-05-14T09:30:{t:06.3f}Z</time></trkpt>'
        for la, lo, al, t in zip(lat, lon, alt, traj.t_s[keep])
    )
    gpx = tmp_path / "drive.gpx"
    gpx.write_text(
        '<?xml version="1.0"?><gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">'
        f"<trk><trkseg>{points}</trkseg></trk></gpx>"
    )
    run = Run(tmp_path / "run")
    run.write_json("ingest", "origin.json", {"lat": frame.lat, "lon": frame.lon, "alt": frame.alt})
    with run.writing("simulate"):
        result = simulate(run, SimulateConfig(trajectory=gpx))
    table = read_table(run.path("simulate", "trajectories.csv"))
    end = np.hypot(table["x"][-1] - traj.x[keep][-1], table["y"][-1] - traj.y[keep][-1])
    assert end < 0.1
    assert result.rms_error_m < 0.05 and result.source.endswith("drive.gpx")
