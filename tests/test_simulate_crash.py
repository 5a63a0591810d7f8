"""Crashes: every vehicle of a scene in one world, release at contact, collisions.json (issue 12 items 1-3)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import assert_clean_failure
from stages.scene import ObstacleSpec
from stages.simulate.bumpers import THICKNESS_M, WHEEL_CLEARANCE_M, crush_depth_m, end_x_m
from stages.simulate.contacts import clock_position, pdof_deg
from stages.simulate.leadin import LeadIn
from stages.simulate.presets import PRESETS
from stages.simulate.simulation import SceneVehicle, simulate_scene
from stages.trajectory import Trajectory

SEDAN = PRESETS["sedan"]
STRIKER_M_S, LEAD_M_S, GAP_M, DURATION_S = 10.0, 5.0, 5.0, 3.0
CONTACT_S = GAP_M / (STRIKER_M_S - LEAD_M_S)
"""When the striker's nose meets the lead's tail by the input geometry (both sedans)."""
AT_SPEED = LeadIn(initial_speed_m_s=20.0, settle_s=0.5)


def _line(x0_m: float, speed_m_s: float, duration_s: float = DURATION_S, y_m: float = 0.0) -> Trajectory:
    t = np.arange(0.0, duration_s + 1e-9, 1 / 30)
    return Trajectory(t, x0_m + speed_m_s * t, np.full_like(t, y_m), np.zeros_like(t), np.zeros_like(t), np.full_like(t, speed_m_s))


def _rear_end(after_contact: str):
    striker, lead = _line(0.0, STRIKER_M_S), _line(SEDAN.length_m + GAP_M, LEAD_M_S)
    vehicles = [SceneVehicle("striker", SEDAN, striker), SceneVehicle("lead", SEDAN, lead)]
    return vehicles, simulate_scene(vehicles, lead=AT_SPEED, after_contact=after_contact)


@pytest.fixture(scope="module")
def braking():
    return _rear_end("brake")


@pytest.fixture(scope="module")
def rolling():
    return _rear_end("roll")


def test_first_contact_when_the_noses_meet_by_the_input(braking):
    _, scene = braking
    largest = max(e["impulse_ns"] for e in scene.collisions)
    impacts = [e for e in scene.collisions if e["impulse_ns"] > 0.05 * largest]  # later light touches, at rest
    assert len(impacts) == 1 and impacts[0] is scene.collisions[0]
    event = scene.collisions[0]
    assert event["bodies"] == ["striker", "lead"]
    assert event["t_first_contact_s"] == pytest.approx(CONTACT_S, abs=0.02)
    # a crash pulse, with the few knocks of the two skidding cars after it (the last at 0.37 s)
    assert event["t_first_contact_s"] < event["t_pulse_end_s"] < event["t_first_contact_s"] + 0.4
    assert event["t_separation_s"] >= event["t_pulse_end_s"]  # braking together, they stay in touch a while
    assert {g.split("/")[1].rsplit("_", 1)[0] for g in event["geoms"]} == {"bumper_front", "bumper_rear"}
    assert all(g.startswith("striker/bumper_front") or g.startswith("lead/bumper_rear") for g in event["geoms"])
    point = event["contact_point_enu_m"]
    assert point[0] == pytest.approx(SEDAN.length_m - SEDAN.rear_overhang_m + STRIKER_M_S * CONTACT_S, abs=0.3)
    assert abs(point[1]) < 0.3 and event["normal_enu"][0] == pytest.approx(1.0, abs=0.05)  # striker -> lead
    assert event["peak_force_n"] > 1e4


def test_released_cars_follow_physics_not_the_input(braking):
    vehicles, scene = braking
    for v, out in zip(vehicles, scene.vehicles):
        assert out.release_t_s == pytest.approx(CONTACT_S, abs=0.02)
        assert out.errors_before_contact.rms_m < 0.1
        assert out.errors_after_contact.max_m > 1.0  # braked, while the input drives on
        after = out.t_s > out.release_t_s + 0.3
        assert (np.diff(out.speed[after]) <= 1e-3).all()  # slowing down under full brakes
    held = scene.vehicles[0].steer_rad[scene.vehicles[0].released]
    assert np.ptp(held) < 1e-9  # steering held


def test_impulses_momentum_and_delta_v_agree(rolling):
    vehicles, scene = rolling
    event = scene.collisions[0]
    striker, lead = event["vehicles"]["striker"], event["vehicles"]["lead"]
    j_s, j_l = np.array(striker["impulse_ns"]), np.array(lead["impulse_ns"])
    assert np.linalg.norm(j_s + j_l) <= 0.05 * np.linalg.norm(j_l)  # equal and opposite
    assert np.allclose(lead["mass_kg"] * np.array(lead["delta_v_m_s"]), j_l)  # delta-V: the impulse over the mass
    assert lead["delta_v_kmh"] == pytest.approx(3.6 * lead["delta_v_magnitude_m_s"])
    # rolling cars: the crash is all that changes their speed, so delta-V is their speed's change
    for name, out in zip(("striker", "lead"), scene.vehicles):
        before, after = np.interp([event["t_first_contact_s"] - 0.02, event["t_separation_s"] + 0.02], out.t_s, out.speed)
        assert event["vehicles"][name]["delta_v_magnitude_m_s"] == pytest.approx(abs(after - before), rel=0.1)
    # equal cars: each changes by (1 + restitution) / 2 of the closing speed; the yielding bumpers
    # take the energy, so the restitution is near zero (0 to 0.2)
    assert 0.48 * (STRIKER_M_S - LEAD_M_S) < lead["delta_v_magnitude_m_s"] < 0.6 * (STRIKER_M_S - LEAD_M_S)


def test_the_struck_bumpers_crush_and_stay_crushed(braking):
    _, scene = braking
    event = scene.collisions[0]
    striker, lead = scene.vehicles
    front, rear = slice(0, 3), slice(3, 6)
    for out, struck, spared in ((striker, front, rear), (lead, rear, front)):
        peak = out.bumper_crush_m.max(axis=0)
        assert (peak[struck] > 0.02).all() and (peak[spared] < 0.002).all()
        assert (out.bumper_crush_m[-1, struck] >= 0.8 * peak[struck]).all()  # a permanent set, not a spring
    reported = event["vehicles"]["striker"]["max_crush_m"]
    assert reported["bumper_front_centre"] == pytest.approx(striker.bumper_crush_m[:, 1].max(), abs=3e-3)
    deepest = max(max(v["max_crush_m"].values()) for v in event["vehicles"].values())
    assert event["max_penetration_m"] <= deepest  # the cars overlap no deeper than they crushed


def test_a_crushed_bumper_stops_short_of_the_wheel():
    """Into a wall at 20 m/s: the front crushes to its full depth, and no further."""
    wall = ObstacleSpec(name="wall", position=(SEDAN.length_m + 12.0, 0.0, 0.0), size=(1.0, 4.0, 1.5))
    scene = simulate_scene([SceneVehicle("car", SEDAN, _line(0.0, 20.0, 1.5))], [wall], lead=AT_SPEED)
    crush = scene.vehicles[0].bumper_crush_m[:, :3]
    depth = crush_depth_m(SEDAN, "front")
    assert depth - 0.01 < crush.max() < depth + WHEEL_CLEARANCE_M  # used it all, a 72 km/h barrier hit
    back_face_x = end_x_m(SEDAN, "front") - THICKNESS_M - crush.max()
    assert back_face_x > SEDAN.wheelbase_m + SEDAN.wheel_radius_m  # in front of the front tyre


def test_pdof_of_a_rear_end_hit(rolling):
    _, scene = rolling
    vehicles = scene.collisions[0]["vehicles"]
    assert vehicles["lead"]["pdof_deg"] == pytest.approx(180.0, abs=5.0) and vehicles["lead"]["pdof_clock"] == 6
    assert min(vehicles["striker"]["pdof_deg"], 360 - vehicles["striker"]["pdof_deg"]) < 5.0
    assert vehicles["striker"]["pdof_clock"] == 12


def test_pdof_convention():
    assert pdof_deg(np.array([-1.0, 0.0])) == 0.0 and clock_position(0.0) == 12  # pushed back: from ahead
    assert pdof_deg(np.array([0.0, 1.0])) == pytest.approx(90.0) and clock_position(90.0) == 3  # from the right
    assert pdof_deg(np.array([0.0, -1.0])) == pytest.approx(270.0) and clock_position(270.0) == 9


def test_an_obstacle_hit_names_the_obstacle():
    wall = ObstacleSpec(name="wall", position=(SEDAN.length_m + 8.0, 0.0, 0.0), size=(1.0, 4.0, 1.5))
    scene = simulate_scene([SceneVehicle("car", SEDAN, _line(0.0, 8.0, 2.0))], [wall], lead=AT_SPEED)
    event = scene.collisions[0]
    assert event["bodies"] == ["car", "wall"] and "obstacle/wall" in event["geoms"]
    assert list(event["vehicles"]) == ["car"]
    assert event["t_first_contact_s"] == pytest.approx((8.0 - 0.5 + SEDAN.rear_overhang_m) / 8.0, abs=0.02)
    assert min(event["vehicles"]["car"]["pdof_deg"], 360 - event["vehicles"]["car"]["pdof_deg"]) < 5.0


def test_the_others_drive_on_the_egos_ground_far_from_its_path():
    """The ego's measured heights (a 2 % climb, 2 m below the file heights of the others) shape the
    road; a car whose lead-in and drive lie 60 m off the ego's path still stands on it and follows."""
    ego = _line(0.0, 8.0, 4.0)
    ego = Trajectory(ego.t_s, ego.x, ego.y, 0.02 * ego.x - 2.0, ego.yaw, ego.speed)
    far = _line(0.0, 12.0, 4.0, y_m=60.0)  # from rest its lead-in starts ~50 m behind x = 0
    scene = simulate_scene([SceneVehicle("ego", SEDAN, ego), SceneVehicle("far", SEDAN, far)])
    ego_out, far_out = scene.vehicles
    assert not ego_out.ground.is_flat
    assert far_out.errors.max_m < 0.05 and ego_out.errors.max_m < 0.05
    road_z = ego_out.ground.height_at(far_out.x[far_out.input_start:], far_out.y[far_out.input_start:])
    assert np.abs(far_out.z[far_out.input_start:] - road_z).max() < 0.05  # on the road, not on its file's z = 0


def test_obstacles_stand_on_the_egos_ground():
    ego = _line(0.0, 8.0, 2.0)
    ego = Trajectory(ego.t_s, ego.x, ego.y, np.full_like(ego.t_s, -3.0), ego.yaw, ego.speed)
    wall = ObstacleSpec(name="wall", position=(SEDAN.length_m + 8.0, 0.0, 0.0), size=(1.0, 4.0, 1.5))
    scene = simulate_scene([SceneVehicle("car", SEDAN, ego)], [wall], lead=AT_SPEED)
    assert [event["bodies"] for event in scene.collisions] == [["car", "wall"]]  # not 3 m over the car's roof


def test_feasibility_is_judged_before_the_release_only(braking):
    """After the contact the input is the crash itself (here it drives on through the other car),
    which no driver can be asked to follow; before it, these inputs ask nothing beyond a sedan."""
    vehicles, scene = braking
    kinked = _line(0.0, STRIKER_M_S)
    stop = kinked.t_s > CONTACT_S
    kinked.speed[stop] = 0.0  # an impossible instant stop in the input, after the contact
    assert all(out.infeasible == [] for out in scene.vehicles)
    rerun = simulate_scene([SceneVehicle("striker", SEDAN, kinked), vehicles[1]], lead=AT_SPEED)
    assert rerun.vehicles[0].release_t_s is not None and rerun.vehicles[0].infeasible == []


def test_vehicles_apart_touch_nothing():
    vehicles = [SceneVehicle("a", SEDAN, _line(0.0, 8.0, 1.0)), SceneVehicle("b", SEDAN, _line(0.0, 8.0, 1.0, y_m=5.0))]
    scene = simulate_scene(vehicles, lead=AT_SPEED)
    assert scene.collisions == [] and all(out.release_t_s is None for out in scene.vehicles)
    assert all(np.abs(out.bumper_crush_m).max() < 1e-4 for out in scene.vehicles)


def _write(path, traj: Trajectory):
    rows = ["t_s,x,y,z,yaw,speed"] + [",".join(f"{v:.6f}" for v in row) for row in zip(*(traj.t_s, traj.x, traj.y, traj.z, traj.yaw, traj.speed))]
    path.write_text("\n".join(rows) + "\n")


def _clip_with(make_clip, name, vehicles):
    """A tiny clip whose scene lists ``vehicles`` (name -> trajectory), written into its folder."""
    specs = [{"name": vehicle, "trajectory": f"{vehicle}.csv"} for vehicle in vehicles]
    clip = make_clip(name, scene_extra={"vehicles": specs})
    for vehicle, traj in vehicles.items():
        _write(clip / f"{vehicle}.csv", traj)
    return clip


def test_in_a_sideswipe_the_crash_friction_bounds_the_impulse_along_the_flank():
    """A car drifting 0.6 m into the flank of a slower one beside it: the impulse along the flank
    is at most crash_friction times the one across it (at the limit while the shells slide)."""
    from stages.trajectory import from_positions

    t = np.arange(0.0, 4.0 + 1e-9, 1 / 30)
    s = np.clip(t - 1.5, 0.0, 1.0)
    drifting = from_positions(t, 12.0 * t, SEDAN.width_m + 0.2 - 0.6 * (3 * s**2 - 2 * s**3))
    ratios = []
    for friction in (0.2, 0.8):
        vehicles = [SceneVehicle("slow", SEDAN, _line(10.0, 8.0, 4.0)), SceneVehicle("drifting", SEDAN, drifting)]
        event = simulate_scene(vehicles, lead=LeadIn(initial_speed_m_s=10.0, settle_s=0.5), crash_friction=friction).collisions[0]
        normal, impulse = np.array(event["normal_enu"]), np.array(event["vehicles"]["slow"]["impulse_ns"])
        across = abs(impulse @ normal)
        ratios.append(np.linalg.norm(impulse - (impulse @ normal) * normal) / across)
        assert ratios[-1] <= friction + 0.01
    assert ratios[0] == pytest.approx(0.2, abs=0.02) and ratios[1] > 2 * ratios[0]


def test_a_trajectory_outside_the_clip_is_one_clean_line(cli, make_clip, tmp_path):
    late = _line(0.0, 5.0, 1.0)
    late = Trajectory(late.t_s + 100.0, late.x, late.y + 20.0, late.z, late.yaw, late.speed)
    clip = _clip_with(make_clip, "late", {"late_car": late})
    assert_clean_failure(cli("--quiet", "run", clip, "--out", tmp_path / "out"), "late_car", "does not overlap")


def test_vehicles_starting_inside_each_other_are_one_clean_line(cli, make_clip, tmp_path):
    ghost = _line(0.5, 5.0, 1.0, y_m=0.2)  # on the ego, which starts near the origin
    clip = _clip_with(make_clip, "ghost", {"ghost": ghost})
    assert_clean_failure(cli("--quiet", "run", clip, "--out", tmp_path / "out"), "'ego'", "'ghost'", "inside each other")


def test_the_stage_writes_every_vehicle_and_the_collisions(cli, make_clip, tmp_path):
    clip = _clip_with(make_clip, "apart", {"neighbour": _line(0.0, 5.0, 1.5, y_m=12.0)})
    out = tmp_path / "out"
    assert cli("--quiet", "run", clip, "--out", out).code == 0
    stats = json.loads((out / "simulate" / "stats.json").read_text())
    assert set(stats["vehicles"]) == {"ego", "neighbour"} and stats["vehicles"]["neighbour"]["rms_error_m"] < 0.2
    assert stats["rms_error_m"] == stats["vehicles"]["ego"]["rms_error_m"] and stats["contact_t_s"] is None
    assert stats["near_misses"] == []  # 12 m apart
    assert json.loads((out / "simulate" / "collisions.json").read_text()) == []
    assert (out / "simulate" / "bumpers.csv").read_text().splitlines() == ["vehicle,part,t_s,crush_m,turn_rad"]  # none moved
    assert sorted(p.name for p in (out / "simulate" / "meshes").iterdir()) == ["ego.glb", "neighbour.glb"]
    table = (out / "simulate" / "trajectories.csv").read_text().splitlines()
    names = [row.split(",")[0] for row in table[1:]]
    assert names[0] == "ego" and names[-1] == "neighbour" and names == sorted(names, key=["ego", "neighbour"].index)
