"""Bad scene and camera files: one line naming the file and the field, exit 2, no traceback, and
no stage output left behind. Covers the scene's name, origin, time, vehicles (presets, overrides,
names), obstacles, the paths it names (also through symlinks), and every camera field."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import assert_clean_failure
from stages.config import load_yaml
from stages.errors import InputError

NAN, INF = float("nan"), float("inf")


def edit_yaml(path: Path, **fields) -> None:
    data = yaml.safe_load(path.read_text())
    data.update(fields)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def ingest(cli, clip: Path, out: Path):
    return cli("--quiet", "run", clip, "--out", out, "--until", "ingest")


def assert_no_ingest_output(out: Path) -> None:
    assert not (out / "ingest").exists()
    assert not list(out.glob(".ingest*"))


def assert_refused(cli, clip: Path, tmp_path: Path, *fragments: str) -> str:
    out = tmp_path / "out"
    line = assert_clean_failure(ingest(cli, clip, out), *fragments)
    assert_no_ingest_output(out)
    return line


def write_trajectory(path: Path, rows: int = 5) -> Path:
    t = np.arange(rows, dtype=float)
    path.write_text("t_s,x,y\n" + "".join(f"{ti},{3 * ti},0\n" for ti in t))
    return path


# -- the file itself --------------------------------------------------------------------------
def test_missing_clip_folder(cli, tmp_path):
    assert_clean_failure(cli("run", tmp_path / "nowhere"), "nowhere", "no such scene file")


def test_invalid_yaml_names_the_line(cli, make_clip, tmp_path):
    clip = make_clip()
    (clip / "scene.yaml").write_text("name: x\nvideo: [unclosed\n")
    assert_refused(cli, clip, tmp_path, "scene.yaml", "not valid YAML at line")


@pytest.mark.parametrize("name", ["scene.yaml", "camera.yaml"])
def test_a_file_that_is_not_utf8(cli, make_clip, tmp_path, name):
    clip = make_clip()
    (clip / name).write_bytes("name: Zürich\n".encode("latin-1"))
    assert_refused(cli, clip, tmp_path, name, "not UTF-8")


def test_a_yaml_file_that_cannot_be_read_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot be read"):
        load_yaml(tmp_path)  # a directory


def test_unknown_scene_field_is_named(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"vidoe": "video.mp4"})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'vidoe'", "unknown field")


def test_wrong_type_in_a_scene_field_is_named(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"time_offset_s": "soon"})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'time_offset_s'")


# -- name -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../x", "/abs", "", ".", "..", "a/b", ".hidden", "a b", "x" * 101])
def test_the_scene_name_must_be_a_plain_folder_name(cli, make_clip, tmp_path, name):
    clip = make_clip(scene_extra={"name": name})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'name'", "plain folder name")


def test_a_default_name_from_an_odd_folder_name_is_made_plain(cli, make_clip, tmp_path, monkeypatch):
    clip = make_clip(name=".my clip (1)")
    scene = yaml.safe_load((clip / "scene.yaml").read_text())
    del scene["name"]
    (clip / "scene.yaml").write_text(yaml.safe_dump(scene))
    monkeypatch.chdir(tmp_path)
    assert cli("--quiet", "run", clip, "--until", "ingest").code == 0
    assert (tmp_path / "outputs" / "_my_clip__1_" / "ingest" / "stats.json").is_file()


# -- origin and time --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "field, value",
    [("lat", 90.5), ("lat", -91.0), ("lon", 180.5), ("lon", -181.0), ("alt", -2000.0), ("alt", 20000.0),
     ("lat", NAN), ("lon", INF)],
)  # fmt: skip
def test_origin_out_of_range(cli, make_clip, tmp_path, field, value):
    origin = {"lat": 47.3769, "lon": 8.5417, "alt": 408.0, field: value}
    clip = make_clip(scene_extra={"origin": origin})
    assert_refused(cli, clip, tmp_path, "scene.yaml", f"field 'origin.{field}'")


def test_a_start_time_and_an_offset_together(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"time_offset_s": 1.0})  # make_clip gives video_start_utc
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'time_offset_s'", "not both")


def test_a_start_time_without_a_time_zone_is_named(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"video_start_utc": "2026-05-14T09:30:00"})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'video_start_utc'", "time zone")


@pytest.mark.parametrize("value", [NAN, INF])
def test_a_time_offset_must_be_finite(cli, make_clip, tmp_path, value):
    clip = make_clip()
    scene = yaml.safe_load((clip / "scene.yaml").read_text())
    del scene["video_start_utc"]
    scene["time_offset_s"] = value
    (clip / "scene.yaml").write_text(yaml.safe_dump(scene))
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'time_offset_s'", "finite")


# -- vehicles ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "vehicles, field",
    [([{"name": "other"}, {"name": "other"}], "vehicles.1.name"), ([{"name": "ego"}], "vehicles.0.name")],
    ids=["twice", "the_ego_s_name"],
)
def test_two_vehicles_with_one_name(cli, make_clip, tmp_path, vehicles, field):
    clip = make_clip(scene_extra={"vehicles": vehicles})
    assert_refused(cli, clip, tmp_path, "scene.yaml", f"field '{field}'", "already the name")


def test_a_vehicle_needs_a_name(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"vehicles": [{"name": ""}]})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'vehicles.0.name'")


@pytest.mark.parametrize("where", ["ego", "vehicles.0"])
def test_an_unknown_preset(cli, make_clip, tmp_path, where):
    spec = {"name": "other", "preset": "truck"}
    clip = make_clip(scene_extra={"ego": spec} if where == "ego" else {"vehicles": [spec]})
    assert_refused(cli, clip, tmp_path, "scene.yaml", f"field '{where}.preset'", "unknown vehicle preset 'truck'")


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"mass_kg": -1500}, "mass_kg"),
        ({"mass_kg": 60}, "mass_kg"),  # lighter than its own wheels
        ({"wheelbase_m": 0}, "wheelbase_m"),
        ({"wheelbase_m": 4.5}, "wheelbase_m"),  # plus the rear overhang, longer than the car
        ({"track_m": 2.0}, "track_m"),  # wider than the car
        ({"wheel_radius_m": 0.8}, "wheel_radius_m"),  # taller than the car
        ({"com_height_m": 1.6}, "com_height_m"),
        ({"tyre_friction": 0}, "tyre_friction"),
        ({"suspension_damping_ratio": 0}, "suspension_damping_ratio"),
        ({"max_steer_rad": 1.6}, "max_steer_rad"),  # past 90 degrees
        ({"max_drive_torque_nm": -1}, "max_drive_torque_nm"),
        ({"mass_kg": NAN}, "mass_kg"),
        ({"mas_kg": 1500}, "mas_kg"),
    ],
)
def test_ego_overrides_out_of_range(cli, make_clip, tmp_path, overrides, field):
    clip = make_clip(scene_extra={"ego": {"name": "ego", "preset": "sedan", "overrides": overrides}})
    assert_refused(cli, clip, tmp_path, "scene.yaml", f"field 'ego.overrides.{field}'")


def test_the_overrides_of_a_vehicle_nobody_simulates_are_checked_too(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"vehicles": [{"name": "parked", "preset": "van", "overrides": {"length_m": 0}}]})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'vehicles.0.overrides.length_m'", "greater than 0")


def test_sound_overrides_are_accepted(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"ego": {"name": "ego", "preset": "suv", "overrides": {"mass_kg": 2300}}})
    assert ingest(cli, clip, tmp_path / "out").code == 0


# -- obstacles --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "obstacle, field",
    [
        ({"size": [0.0, 1.0, 1.0]}, "size.0"),
        ({"size": [1.0, -1.0, 1.0]}, "size.1"),
        ({"size": [1.0, 1.0]}, "size.2"),  # a third component missing
        ({"position": [NAN, 0.0, 0.0]}, "position.0"),
        ({"position": [0.0, INF, 0.0]}, "position.1"),
        ({"yaw_deg": INF}, "yaw_deg"),
        ({"shape": "sphere"}, "shape"),
    ],
)
def test_obstacles_out_of_range(cli, make_clip, tmp_path, obstacle, field):
    spec = {"name": "pole", "position": [1.0, 2.0, 0.0], "size": [0.3, 0.3, 4.0], **obstacle}
    clip = make_clip(scene_extra={"obstacles": [spec]})
    assert_refused(cli, clip, tmp_path, "scene.yaml", f"field 'obstacles.0.{field}'")


# -- paths ------------------------------------------------------------------------------------
def test_missing_video_file_is_named(cli, make_clip, tmp_path):
    clip = make_clip()
    (clip / "video.mp4").unlink()
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'video'", "no such file")


@pytest.mark.parametrize("value", ["../outside.nmea", str(Path("/etc/hostname"))])
def test_a_path_escaping_the_scene_folder(cli, make_clip, tmp_path, value):
    clip = make_clip()
    (tmp_path / "outside.nmea").write_text((clip / "gps.nmea").read_text())
    edit_yaml(clip / "scene.yaml", gps=value)
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'gps'", "escapes the scene's folder")


@pytest.mark.parametrize("field", ["gps", "camera", "video"])
def test_a_symlink_leading_out_of_the_scene_folder(cli, make_clip, tmp_path, field):
    clip = make_clip()
    name = {"gps": "gps.nmea", "camera": "camera.yaml", "video": "video.mp4"}[field]
    (clip / name).rename(tmp_path / name)
    (clip / name).symlink_to(tmp_path / name)
    assert_refused(cli, clip, tmp_path, "scene.yaml", f"field '{field}'", "escapes the scene's folder")


def test_a_symlinked_folder_leading_out_of_the_scene_folder(cli, make_clip, tmp_path):
    clip = make_clip()
    write_trajectory(tmp_path / "crossing.csv")
    (clip / "vehicles").symlink_to(tmp_path)
    edit_yaml(clip / "scene.yaml", vehicles=[{"name": "crossing", "trajectory": "vehicles/crossing.csv"}])
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'vehicles.0.trajectory'", "escapes")


def test_a_symlink_within_the_scene_folder_is_fine(cli, make_clip, tmp_path):
    clip = make_clip()
    (clip / "logs").mkdir()
    (clip / "gps.nmea").rename(clip / "logs" / "drive.nmea")
    (clip / "gps.nmea").symlink_to(Path("logs") / "drive.nmea")
    assert ingest(cli, clip, tmp_path / "out").code == 0


def test_the_simulate_trajectory_of_the_scene_stays_in_its_folder(cli, make_clip, tmp_path):
    write_trajectory(tmp_path / "drive.csv")
    clip = make_clip(scene_extra={"stages": {"simulate": {"trajectory": "../drive.csv"}}})
    assert_refused(cli, clip, tmp_path, "scene.yaml", "field 'stages.simulate.trajectory'", "escapes")


def test_the_simulate_trajectory_of_the_scene_is_relative_to_its_folder(cli, make_clip, tmp_path):
    clip = make_clip(scene_extra={"stages": {"simulate": {"trajectory": "drive.csv"}}})
    write_trajectory(clip / "drive.csv")
    out = tmp_path / "out"
    assert ingest(cli, clip, out).code == 0
    recorded = json.loads((out / "run.json").read_text())["config"]["simulate"]["trajectory"]
    assert recorded == os.path.join(clip, "drive.csv")


@pytest.mark.parametrize("where", ["ego", "vehicles.0"])
def test_the_trajectory_of_a_vehicle_nobody_simulates_yet_is_read(cli, make_clip, tmp_path, where):
    clip = make_clip()
    (clip / "bad.csv").write_text("t_s,x,y\n0,0,0\n1,inf,0\n")
    spec = {"name": "other", "trajectory": "bad.csv"}
    edit_yaml(clip / "scene.yaml", **({"ego": spec} if where == "ego" else {"vehicles": [spec]}))
    assert_refused(cli, clip, tmp_path, "bad.csv", "column 'x'", "data row 2")


# -- camera -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "fields, field",
    [
        ({"width": 0}, "width"),
        ({"width": -160}, "width"),
        ({"width": 20000}, "width"),
        ({"height": 0}, "height"),
        ({"fx": 0.0}, "fx"),
        ({"fx": -120.0}, "fx"),
        ({"fy": 0.0}, "fy"),
        ({"fx": NAN}, "fx"),
        ({"cx": -1.0}, "cx"),
        ({"cx": 160.0}, "cx"),  # the last pixel's centre is 159
        ({"cy": 96.0}, "cy"),
        ({"cy": INF}, "cy"),
        ({"fx": None, "hfov_deg": 0.0}, "hfov_deg"),
        ({"fx": None, "hfov_deg": 180.0}, "hfov_deg"),
        ({"fx": None, "hfov_deg": 240.0}, "hfov_deg"),
        ({"fx": None, "fy": None}, "fx"),  # neither a focal length nor a field of view
        ({"model": "FISHEYE"}, "model"),
        ({"model": "SIMPLE_RADIAL", "distortion": [NAN]}, "distortion.0"),
        ({"model": "SIMPLE_RADIAL", "distortion": [0.1, 0.2]}, "distortion"),
        ({"mount": {"position_m": [NAN, 0.0, 1.3]}}, "mount.position_m.0"),
        ({"mount": {"rpy_deg": [0.0, INF, 0.0]}}, "mount.rpy_deg.1"),
        ({"gps_antenna_m": [1.2, NAN, 1.4]}, "gps_antenna_m.1"),
        ({"hood_mask_rows": 96}, "hood_mask_rows"),
        ({"hood_mask_rows": -1}, "hood_mask_rows"),
    ],
)
def test_camera_fields_out_of_range(cli, make_clip, tmp_path, fields, field):
    clip = make_clip(camera_extra=fields)
    assert_refused(cli, clip, tmp_path, "camera.yaml", f"field '{field}'")


def test_camera_field_problems_say_what_is_wrong(cli, make_clip, tmp_path):
    clip = make_clip(camera_extra={"model": "OPENCV", "distortion": [0.1, 0.2]})
    assert_refused(cli, clip, tmp_path, "camera.yaml", "distortion has 2 values")


def test_camera_resolution_must_match_the_video(cli, make_clip, tmp_path):
    clip = make_clip(camera_extra={"width": 640, "height": 360})
    assert_refused(cli, clip, tmp_path, "camera.yaml", "640x360", "160x96")
