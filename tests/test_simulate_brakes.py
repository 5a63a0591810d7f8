"""Brakes on all four wheels: a split per preset, ABS by default, locked wheels selectable."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from conftest import SAMPLE_VIDEOS
from pipeline.evaluation.ground_truth import vehicle_truth
from stages.simulate.fleet import Fleet
from stages.simulate.ground import Ground
from stages.simulate.presets import PRESETS
from stages.simulate.simulation import simulate_vehicle
from stages.simulate.stage import SimulateConfig
from stages.simulate.vehicle import GRAVITY_M_S2, world_mjcf

SEDAN = PRESETS["sedan"]
MU_G = SEDAN.tyre_friction * GRAVITY_M_S2
FULL_BRAKE_NM = -1e5
"""Far beyond every brake's limit."""


def _car(brakes: str):
    model = mujoco.MjModel.from_xml_string(world_mjcf([("ego/", SEDAN, (0.0, 0.0, 0.0), 0.0)], Ground(0.0), 0.002))
    data = mujoco.MjData(model)
    car = Fleet(model, ["ego/"], [SEDAN], brakes)
    car.apply(data, 0.0, 0.0, hold=True)
    mujoco.mj_step(model, data, nstep=150)  # settle on the suspension
    return model, data, car


def _full_stop(brakes: str, speed_m_s: float = 20.0):
    """Mean deceleration (m/s^2) of a full stop from ``speed_m_s``, and per wheel the distance its
    rim rolled over the distance the car travelled (1: rolling, 0: locked)."""
    model, data, car = _car(brakes)
    car.spawn(data, 0.0, 0.0, data.qpos[2], 0.0, speed_m_s)
    spin_qpos = model.jnt_qposadr[model.dof_jntid[car.spin_dofs[0]]]
    start_x, start_angle_rad = car.states(data).x[0], data.qpos[spin_qpos].copy()
    dt_s, t_s = 0.01, 0.0
    while car.states(data).speed[0] > 0.05:
        car.apply(data, 0.0, FULL_BRAKE_NM, hold=False)
        mujoco.mj_step(model, data, nstep=5)
        t_s += dt_s
        assert t_s < 10.0, "the car did not stop"
    rolled_m = (data.qpos[spin_qpos] - start_angle_rad) * SEDAN.wheel_radius_m
    return speed_m_s / t_s, rolled_m / (car.states(data).x[0] - start_x)


def test_abs_stops_a_sedan_near_mu_g_with_its_wheels_rolling():
    decel, rim_ratio = _full_stop("abs")
    assert decel >= 0.85 * MU_G
    assert rim_ratio == pytest.approx(np.ones(4), abs=0.03)  # rolling, at up to ~2 % slip at the edge of the grip


def test_locked_wheels_slide_and_stop_no_better_than_the_friction_allows():
    abs_decel, _ = _full_stop("abs")
    decel, rim_ratio = _full_stop("locked")
    # the wheels slide: slip above 75 %, far past a tyre's peak (10-20 %); MuJoCo's soft brake and
    # tyre constraints let a locked wheel creep at up to a fifth of the car's speed
    assert np.all(np.abs(rim_ratio) < 0.25)
    # MuJoCo's sliding friction equals its static one (no drop for a locked tyre), so the
    # locked stop reaches mu*g but no more, and is within 10 % of the ABS stop
    assert decel <= 1.02 * MU_G
    assert decel - abs_decel < 0.1 * MU_G


def test_a_moderate_brake_is_split_front_rear_by_the_preset():
    model, data, car = _car("abs")
    car.apply(data, 0.0, -2000.0, hold=False)  # well within every wheel's grip
    brake_nm = model.dof_frictionloss[car.spin_dofs[0]] - car.rolling_resistance_nm[0]
    assert brake_nm.sum() == pytest.approx(2000.0)
    assert brake_nm[:2].sum() / brake_nm.sum() == pytest.approx(SEDAN.brake_front_share)
    assert brake_nm[0] == pytest.approx(brake_nm[1]) and brake_nm[2] == pytest.approx(brake_nm[3])


def test_abs_holds_each_brake_below_its_tyres_grip():
    model, data, car = _car("abs")
    car.apply(data, 0.0, FULL_BRAKE_NM, hold=False)
    brake_nm = model.dof_frictionloss[car.spin_dofs[0]] - car.rolling_resistance_nm[0]
    grip_nm = SEDAN.tyre_friction * car.wheel_loads_n(data)[0] * SEDAN.wheel_radius_m
    assert np.all(brake_nm < grip_nm)
    assert car.wheel_loads_n(data)[0].sum() == pytest.approx(SEDAN.mass_kg * GRAVITY_M_S2, rel=0.02)


def test_rear_end_emergency_stop_before_contact_is_feasible():
    truth = vehicle_truth(SAMPLE_VIDEOS / "rear_end", until_first_contact=True)
    out = simulate_vehicle(truth, SEDAN)
    assert not [i for i in out.infeasible if i.reason == "braking"]
    assert out.errors.max_m < 0.05


def test_brakes_setting_is_validated():
    assert SimulateConfig().brakes == "abs"
    assert SimulateConfig(brakes="locked").brakes == "locked"
    with pytest.raises(ValueError, match="brakes"):
        SimulateConfig(brakes="drum")
