"""The stress set: ISO 3888-1 double lane changes, a 15 m hairpin and an emergency stop, made in code."""
from __future__ import annotations

import numpy as np
import pytest

from sample_videos import stress
from stages.simulate.feasibility import USABLE_GRIP, demands
from stages.simulate.leadin import LeadIn
from stages.simulate.metrics import errors_against
from stages.simulate.presets import PRESETS
from stages.simulate.simulation import reference_for
from stages.simulate.vehicle import ABS_GRIP_SHARE
from stages.simulate.world import (
    DEFAULT_CONTROL_RATE_HZ,
    DEFAULT_TIMESTEP_S,
    World,
    WorldVehicle,
    physics_steps_per_control,
)

CASES = {c.name: c for c in stress.stress_cases()}
LANE_CHANGES = [name for name in CASES if name.startswith("lane_change")]
G = stress.GRAVITY_M_S2


def curvature_1_m(traj) -> np.ndarray:
    return np.gradient(traj.yaw, traj.t_s) / np.maximum(traj.speed, 1.0)


def test_the_set_holds_six_sedan_lane_changes_a_van_lane_change_a_hairpin_and_a_stop():
    def kmh_and_mu(preset):
        cases = [CASES[n] for n in LANE_CHANGES if CASES[n].preset == preset]
        return sorted((round(c.trajectory.speed[0] * 3.6), c.road_friction) for c in cases)

    assert kmh_and_mu("sedan") == sorted((v, mu) for v in (60, 80, 100) for mu in (0.9, 0.5))
    assert kmh_and_mu("van") == [(80, 0.9)]
    assert {"hairpin_15m_40kmh", "emergency_stop_100kmh"} <= set(CASES)
    assert len(CASES) == 9 and all(c.preset in PRESETS and c.note for c in CASES.values())


@pytest.mark.parametrize("name", CASES)
def test_every_case_starts_at_the_origin_heading_east_on_level_ground_at_30_hz(name):
    traj = CASES[name].trajectory
    assert (traj.x[0], traj.y[0], traj.yaw[0]) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert np.all(traj.z == 0.0)
    assert np.diff(traj.t_s) == pytest.approx(np.full(len(traj) - 1, 1 / 30), abs=1e-9)
    assert np.all(np.isfinite([traj.x, traj.y, traj.yaw, traj.speed]))


def test_iso_3888_1_sections_are_15_30_25_25_15_m_with_a_15_m_run_out():
    lengths = (
        stress.ENTRY_M, stress.OFFSET_M, stress.SIDE_LANE_M, stress.OFFSET_BACK_M, stress.EXIT_M, stress.RUN_OUT_M
    )  # fmt: skip
    assert lengths == (15.0, 30.0, 25.0, 25.0, 15.0, 15.0)
    assert (stress.SIDE_LANE_START_M, stress.EXIT_START_M, stress.COURSE_M) == (45.0, 95.0, 125.0)
    assert stress.LATERAL_OFFSET_M == 3.5


@pytest.mark.parametrize("name", LANE_CHANGES)
def test_lane_change_is_in_the_side_lane_3_5_m_left_and_back_on_the_axis_from_the_exit(name):
    traj = CASES[name].trajectory
    entry, side = traj.x <= 15.0, (traj.x >= 45.0) & (traj.x <= 70.0)
    exit_, offsets = traj.x >= 95.0, ((traj.x > 15.0) & (traj.x < 45.0)) | ((traj.x > 70.0) & (traj.x < 95.0))
    assert np.all(traj.y[entry] == 0.0) and np.all(traj.yaw[entry] == 0.0)
    assert traj.y[side] == pytest.approx(np.full(side.sum(), 3.5), abs=1e-12)
    assert np.all(traj.y[exit_] == 0.0) and np.all(traj.yaw[exit_] == 0.0)
    assert np.all((traj.y[offsets] > 0.0) & (traj.y[offsets] < 3.5))
    # it drives the whole course and run-out: its last sample within one sample's travel of 125 m
    step_m = traj.speed[0] / 30
    assert 125.0 - step_m < traj.x[-1] <= 125.0


def test_centreline_has_continuous_slope_and_curvature_at_every_section_boundary():
    for x_m in (15.0, 45.0, 70.0, 95.0):
        y, dy, d2y = stress.lane_change_centreline(np.array([x_m - 1e-6, x_m + 1e-6]))
        assert np.ptp(y) < 1e-9 and np.abs(dy).max() < 1e-9 and np.abs(d2y).max() < 1e-4


@pytest.mark.parametrize("name", LANE_CHANGES)
def test_lane_change_is_driven_at_its_constant_speed_along_a_smooth_path(name):
    traj = CASES[name].trajectory
    v = traj.speed[0]
    assert round(v * 3.6) in (60, 80, 100) and np.all(traj.speed == v)
    inner = slice(1, -1)  # central differences
    vx, vy = np.gradient(traj.x, traj.t_s), np.gradient(traj.y, traj.t_s)
    assert np.hypot(vx, vy)[inner] == pytest.approx(np.full(len(traj) - 2, v), rel=2e-3)
    assert np.arctan2(vy, vx)[inner] == pytest.approx(traj.yaw[inner], abs=2e-3)
    kappa = curvature_1_m(traj)
    # the quintic's peak d2y/dx2 is 5.77 A / L^2 over the 25 m offset back: 0.032 1/m
    assert np.abs(kappa).max() == pytest.approx(5.7735 * 3.5 / 25.0**2, rel=0.05)
    # C2: curvature changes between samples by no more than its steepest slope, the quintic's
    # third derivative 60 A / L^3, allows over one sample's travel (a jump would be ~0.03 1/m)
    step_m = v / 30
    assert np.abs(np.diff(kappa)).max() <= 1.1 * 60 * 3.5 / 25.0**3 * step_m


def test_hairpin_turns_180_degrees_on_a_15_m_radius_at_40_kmh():
    traj = CASES["hairpin_15m_40kmh"].trajectory
    t_in, t_arc, t_out, t_back = stress.hairpin_times_s()
    arc = (traj.t_s >= t_arc) & (traj.t_s <= t_out)
    # algebraic circle fit (Kasa): x^2 + y^2 = 2 a x + 2 b y + c
    x, y = traj.x[arc], traj.y[arc]
    a, b, c = np.linalg.lstsq(np.stack([2 * x, 2 * y, np.ones_like(x)], 1), x**2 + y**2, rcond=None)[0]
    radius = np.hypot(x - a, y - b)
    assert radius == pytest.approx(np.full(arc.sum(), 15.0), abs=0.005)
    assert np.all(traj.speed == pytest.approx(40 / 3.6))
    assert curvature_1_m(traj)[arc][1:-1] == pytest.approx(np.full(arc.sum() - 2, 1 / 15.0), rel=1e-4)
    assert traj.yaw[-1] - traj.yaw[0] == pytest.approx(np.pi, abs=1e-5)
    assert stress.peak_lateral_m_s2(traj) == pytest.approx((40 / 3.6) ** 2 / 15.0, rel=1e-3)  # 8.23 m/s^2
    straight = (traj.t_s < t_in - 1 / 30) | (traj.t_s > t_back + 1 / 30)  # central differences
    assert np.abs(curvature_1_m(traj)[straight]).max() < 1e-9
    assert np.abs(np.diff(curvature_1_m(traj))).max() < 0.2 / 15.0  # eased in and out


def test_emergency_stop_reaches_standstill_at_0_9_g_built_up_within_0_3_s():
    traj = CASES["emergency_stop_100kmh"].trajectory
    accel = np.gradient(traj.speed, traj.t_s)
    assert traj.speed[0] == pytest.approx(100 / 3.6)
    assert np.all(np.diff(traj.speed) <= 1e-12)
    assert -accel.min() == pytest.approx(0.9 * G, rel=1e-6)
    decel = -accel / (0.9 * G)
    assert traj.t_s[np.argmax(decel > 0.95)] - traj.t_s[np.argmax(decel > 0.05)] <= 0.3
    t_brake, t_stand = stress.stop_times_s()
    stood = traj.t_s >= t_stand
    assert traj.t_s[-1] - t_stand >= 2.0 - 1e-9  # a 2 s hold
    assert np.all(traj.speed[stood] == 0.0) and np.ptp(traj.x[stood]) == 0.0
    assert np.all(traj.speed[traj.t_s < t_stand] > 0.0)
    assert np.all(traj.y == 0.0) and np.all(traj.yaw == 0.0)
    # the path is the speed's integral: 1 s of cruise plus a stop of about v^2 / 2a
    travelled = np.sum((traj.speed[1:] + traj.speed[:-1]) / 2 * np.diff(traj.t_s))
    assert traj.x[-1] == pytest.approx(travelled, abs=0.01)
    assert traj.x[-1] == pytest.approx(27.78 * (1.0 + 0.15) + 27.78**2 / (2 * 0.9 * G), abs=0.5)


def _world(case) -> World:
    """The world :func:`simulate_vehicle` builds for ``case``, compiled but not run."""
    preset = stress.case_preset(case)
    dt_s = physics_steps_per_control(DEFAULT_TIMESTEP_S, DEFAULT_CONTROL_RATE_HZ) * DEFAULT_TIMESTEP_S
    return World([WorldVehicle("ego", preset, reference_for(case.trajectory, preset, LeadIn(), dt_s), 0.0)])


@pytest.mark.parametrize("name", ["lane_change_100kmh_wet", "lane_change_60kmh_dry", "lane_change_80kmh_dry_van"])
def test_the_roads_friction_reaches_the_compiled_tyres_ground_abs_and_feasibility(name):
    case = CASES[name]
    mu = 0.5 if name.endswith("wet") else 0.9
    assert case.road_friction == mu
    preset = stress.case_preset(case)
    assert preset.tyre_friction == mu  # the sedan's own 1.0 is overridden on dry roads too
    world = _world(case)
    assert world.model.geom_friction[world.fleet.tyre_geoms.ravel(), 0] == pytest.approx(np.full(4, mu))
    assert world.model.geom("ground").friction[0] == pytest.approx(mu)
    assert world.fleet.abs_torque_per_load_m == pytest.approx(ABS_GRIP_SHARE * mu * preset.wheel_radius_m)
    assert demands(case.trajectory, preset)["lateral_grip"][1] == pytest.approx(USABLE_GRIP * mu * G)


def test_emergency_stop_run_reports_the_braking_limit_and_the_servo_overshoots_it():
    run = stress.run_case(CASES["emergency_stop_100kmh"])
    assert not run.output.diverged and not run.spun_out
    assert run.limits == ["braking"]
    assert run.errors == errors_against(run.output, CASES["emergency_stop_100kmh"].trajectory)
    # ABS brakes at 0.95 of the grip, the input asks for all of it: the car stops metres beyond
    assert run.errors.max_m > 1.0
    assert abs(run.output.speed[-1]) < 0.05


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pd_servo", "stanley"])
@pytest.mark.parametrize("name", CASES)
def test_the_controller_alone_falls_short_on_every_stress_case(name, controller):
    run = stress.run_case(CASES[name], controller=controller)
    assert not run.output.diverged
    assert run.limits  # every case asks for more than the car has
    assert run.errors.max_m > 0.1
