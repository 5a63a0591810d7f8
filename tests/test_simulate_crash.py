"""Crashes: every vehicle of a scene in one world, release at contact, collisions.json (issue 12 items 1-3)."""
from __future__ import annotations

import numpy as np
import pytest

from stages.scene import ObstacleSpec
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
    assert len(scene.collisions) == 1
    event = scene.collisions[0]
    assert event["bodies"] == ["striker", "lead"]
    assert event["t_first_contact_s"] == pytest.approx(CONTACT_S, abs=0.02)
    assert event["t_first_contact_s"] < event["t_separation_s"] < event["t_first_contact_s"] + 0.3
    assert any(g.startswith("striker/bumper") for g in event["geoms"]) and "lead/shell" in event["geoms"]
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
    _, scene = rolling
    event = scene.collisions[0]
    striker, lead = event["vehicles"]["striker"], event["vehicles"]["lead"]
    j_s, j_l = np.array(striker["impulse_ns"]), np.array(lead["impulse_ns"])
    assert np.linalg.norm(j_s + j_l) <= 0.05 * np.linalg.norm(j_l)  # equal and opposite
    p_s = striker["mass_kg"] * np.array(striker["delta_v_m_s"])
    p_l = lead["mass_kg"] * np.array(lead["delta_v_m_s"])
    assert np.linalg.norm(p_s + p_l) <= 0.1 * np.linalg.norm(p_l)  # momentum conserved over the contact
    assert striker["mass_kg"] * striker["delta_v_magnitude_m_s"] == pytest.approx(
        lead["mass_kg"] * lead["delta_v_magnitude_m_s"], rel=0.1
    )
    assert np.linalg.norm(p_l - j_l) <= 0.15 * np.linalg.norm(j_l)  # the impulse is the momentum change
    assert lead["delta_v_kmh"] == pytest.approx(3.6 * lead["delta_v_magnitude_m_s"])
    # equal cars: each changes by (1 + restitution) / 2 of the closing speed, restitution within 0..1
    assert 0.5 * (STRIKER_M_S - LEAD_M_S) < lead["delta_v_magnitude_m_s"] < 1.0 * (STRIKER_M_S - LEAD_M_S)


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


def test_vehicles_apart_touch_nothing():
    vehicles = [SceneVehicle("a", SEDAN, _line(0.0, 8.0, 1.0)), SceneVehicle("b", SEDAN, _line(0.0, 8.0, 1.0, y_m=5.0))]
    scene = simulate_scene(vehicles, lead=AT_SPEED)
    assert scene.collisions == [] and all(out.release_t_s is None for out in scene.vehicles)
