"""The MuJoCo car: geometry from the preset, suspension, brakes, rolling resistance, bumper."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from stages.simulate.fleet import Fleet, ackermann_angles
from stages.simulate.ground import Ground
from stages.simulate.presets import PRESETS, vehicle_preset
from stages.simulate.vehicle import world_mjcf

SEDAN = PRESETS["sedan"]


def _car(preset=SEDAN, ground=Ground(0.0)):
    model = mujoco.MjModel.from_xml_string(world_mjcf([("ego/", preset, (0.0, 0.0, 0.0), 0.0)], ground, 0.002))
    return model, mujoco.MjData(model), Fleet(model, ["ego/"], [preset])


def _run(model, data, seconds):
    mujoco.mj_step(model, data, nstep=round(seconds / model.opt.timestep))


def test_mjcf_has_the_presets_geometry_in_radians():
    model, data, _ = _car()
    mujoco.mj_forward(model, data)
    wheel = {c: data.body(f"ego/{c}_wheel").xpos for c in ("fl", "fr", "rl", "rr")}
    assert wheel["fl"][0] - wheel["rl"][0] == pytest.approx(SEDAN.wheelbase_m)
    assert wheel["fl"][1] - wheel["fr"][1] == pytest.approx(SEDAN.track_m)
    assert wheel["rl"][2] == pytest.approx(SEDAN.wheel_radius_m)
    assert model.joint("ego/fl_steer").range == pytest.approx([-0.6, 0.6])  # not 0.6 degrees
    assert model.body_subtreemass[model.body("ego/chassis").id] == pytest.approx(SEDAN.mass_kg)


def test_suspension_carries_the_weight_at_its_static_position():
    model, data, _ = _car()
    _run(model, data, 2.0)
    for c in ("fl", "fr", "rl", "rr"):
        assert abs(data.joint(f"ego/{c}_susp").qpos[0]) < 0.01  # not sitting on a travel limit
    assert data.body("ego/chassis").xpos[2] == pytest.approx(0.0, abs=0.002)  # reference point on the ground


def test_a_car_with_no_torque_coasts_to_a_stop_without_rolling_back():
    model, data, car = _car()
    car.spawn(data, 0.0, 0.0, -0.0005, 0.0, 1.0)
    car.apply(data, 0.0, 0.0, hold=False)
    speeds = []
    for _ in range(120):
        _run(model, data, 0.1)
        speeds.append(car.states(data).speed)
    decel = (speeds[0] - speeds[20]) / 2.0
    assert decel == pytest.approx(SEDAN.rolling_resistance * 9.81, rel=0.2)
    assert abs(speeds[-1]) < 0.005


def test_brakes_stop_the_car_and_hold_it_on_a_slope_without_creeping_back():
    # a 10 % ramp as a height field
    x = np.linspace(-50, 50, 101)
    heights = np.tile(0.1 * x, (21, 1))
    ground = Ground(base_z_m=0.0, heights_m=heights, centre_xy_m=(0.0, 0.0), half_size_xy_m=(50.0, 10.0))
    model, data, car = _car(ground=ground)
    car.spawn(data, 0.0, 0.0, 0.0, 0.0, 0.0)
    data.qpos[3:7] = (np.cos(-0.05), 0.0, np.sin(-0.05), 0.0)  # pitched nose-up with the road
    car.apply(data, 0.0, 0.0, hold=True)
    _run(model, data, 1.0)
    start = car.states(data).x
    _run(model, data, 5.0)
    assert abs(car.states(data).x - start) < 0.015  # soft contacts creep, but by < 3 mm/s


def test_ackermann_turns_the_inner_wheel_further():
    left, right = ackermann_angles(0.3, SEDAN.wheelbase_m, SEDAN.track_m)
    assert left > 0.3 > right > 0  # turning left, the left wheel is inside
    # both wheel axes meet the rear axle's line at one point
    assert SEDAN.wheelbase_m / np.tan(left) + SEDAN.track_m / 2 == pytest.approx(
        SEDAN.wheelbase_m / np.tan(right) - SEDAN.track_m / 2
    )


def test_three_bumper_parts_at_each_end_slide_and_turn_on_their_own_joints():
    model, _, _ = _car()
    for end in ("front", "rear"):
        for part in ("left", "centre", "right"):
            assert model.joint(f"ego/bumper_{end}_{part}_slide").type == mujoco.mjtJoint.mjJNT_SLIDE
            assert model.joint(f"ego/bumper_{end}_{part}_turn").type == mujoco.mjtJoint.mjJNT_HINGE


def test_scene_overrides_change_the_model():
    heavy = vehicle_preset("sedan", {"mass_kg": 1900.0, "wheelbase_m": 3.0})
    model, data, _ = _car(heavy)
    mujoco.mj_forward(model, data)
    assert model.body_subtreemass[model.body("ego/chassis").id] == pytest.approx(1900.0)
    assert data.body("ego/fl_wheel").xpos[0] == pytest.approx(3.0)


@pytest.mark.parametrize("module", ["vehicle", "world", "presets"])
def test_each_simulator_module_imports_on_its_own(module):
    """vehicle.py and presets.py import each other: any of them may come first in a fresh interpreter."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", f"import stages.simulate.{module}"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
