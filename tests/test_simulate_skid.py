"""The post-impact skid (stages/simulate/skid.py): locked wheels sliding under Coulomb friction,
applied as forces, because MuJoCo's own sliding tyre contacts lift the car off the ground."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from test_simulate_crash import _line
from test_simulate_world import DT_S

from stages.simulate.leadin import LeadIn
from stages.simulate.presets import PRESETS
from stages.simulate.rollout import rollout
from stages.simulate.servo import PDServo
from stages.simulate.simulation import reference_for
from stages.simulate.vehicle import GRAVITY_M_S2
from stages.simulate.world import DEFAULT_TIMESTEP_S, World, WorldVehicle

SEDAN = PRESETS["sedan"]
STEPS = 50  # 0.1 s of physics


def _skidding_sedan(forward_m_s: float, left_m_s: float, yaw_rate_rad_s: float):
    """A sedan standing on flat ground, its wheels locked and set skidding with its centre of mass
    moving ``forward_m_s`` and ``left_m_s`` and turning at ``yaw_rate_rad_s``."""
    world = World([WorldVehicle("car", SEDAN, reference_for(_line(0.0, 10.0), SEDAN, LeadIn(), DT_S))])
    data = mujoco.MjData(world.model)
    world.load_state(data, world.start_state([0.0]))
    locked = np.ones(1, bool)
    world.fleet.apply(data, np.zeros(1), np.zeros(1), locked)
    centre_of_mass_m = SEDAN.wheelbase_m / 2  # ahead of the reference point (the rear axle)
    data.qvel[world.fleet.root_dofs[0]] = [forward_m_s, left_m_s - yaw_rate_rad_s * centre_of_mass_m, 0, 0, 0, yaw_rate_rad_s]
    data.qvel[world.fleet.spin_dofs[0]] = 0.0
    world.skid.set(world.model, data, locked)
    return world, data


def _skid(world: World, data: mujoco.MjData, steps: int = STEPS) -> dict:
    """Step with the skid's forces: the tyres in contact each step, yaw rate and the centre of
    mass's speed to the left."""
    tyres, chassis = set(world.fleet.tyre_geoms.ravel()), world.model.body("car/chassis").id
    seen = {"tyres_in_contact": [], "yaw_rate_rad_s": [], "left_m_s": []}
    for _ in range(steps):
        mujoco.mj_step(world.model, data)
        world.skid.follow(world.model, data, np.ones(1, bool))
        mujoco.mj_subtreeVel(world.model, data)
        seen["tyres_in_contact"].append(len(tyres & set(data.contact.geom.ravel())))
        seen["yaw_rate_rad_s"].append(data.qvel[world.fleet.root_dofs[0][5]])
        seen["left_m_s"].append(data.subtree_linvel[chassis][1])  # of the centre of mass (the frame rolls)
    return {k: np.asarray(v) for k, v in seen.items()}


def test_a_car_skidding_sideways_keeps_its_tyres_on_the_ground_and_slows_at_mu_g():
    """MuJoCo's own friction lifts a tyre that slides at 6.6 m/s off the ground (on average 0.7
    of four in contact); the skid keeps all four down and decelerates the car at mu g."""
    world, data = _skidding_sedan(0.0, 6.6, 0.0)
    seen = _skid(world, data)
    assert seen["tyres_in_contact"].mean() >= 3.9
    deceleration = (seen["left_m_s"][0] - seen["left_m_s"][-1]) / ((STEPS - 1) * DEFAULT_TIMESTEP_S)
    assert deceleration == pytest.approx(SEDAN.tyre_friction * GRAVITY_M_S2, rel=0.05)


def test_a_car_spinning_on_locked_wheels_slows_its_yaw_as_coulomb_friction_says():
    """Spinning in place, every tyre slides across its arm from the centre of mass: a moment of
    mu m g |r|, on the plan-view box's yaw inertia (MuJoCo's car carries 3-4 % more)."""
    world, data = _skidding_sedan(0.0, 0.0, -1.6)
    seen = _skid(world, data)
    arm_m = np.hypot(SEDAN.wheelbase_m / 2, SEDAN.track_m / 2)
    box_inertia = SEDAN.mass_kg * (SEDAN.length_m**2 + SEDAN.width_m**2) / 12
    expected = SEDAN.tyre_friction * SEDAN.mass_kg * GRAVITY_M_S2 * arm_m / box_inertia
    measured = (seen["yaw_rate_rad_s"][-1] - seen["yaw_rate_rad_s"][0]) / ((STEPS - 1) * DEFAULT_TIMESTEP_S)
    assert measured == pytest.approx(expected, rel=0.1)
    assert seen["tyres_in_contact"].min() == 4


def test_skidding_tyres_touch_the_ground_as_stiffly_as_rolling_ones_but_without_friction():
    world, data = _skidding_sedan(0.0, 0.0, 0.0)
    tyres = world.fleet.tyre_geoms[0]

    def tyre_contacts():
        mujoco.mj_forward(world.model, data)
        rows = np.isin(data.contact.geom, tyres).any(axis=1)
        return data.contact.dim[rows], data.contact.solref[rows], data.contact.solimp[rows]

    dim, solref, solimp = tyre_contacts()
    world.skid.set(world.model, data, np.zeros(1, bool))
    rolling_dim, rolling_solref, rolling_solimp = tyre_contacts()
    assert (dim == 1).all() and (rolling_dim == 3).all() and len(dim) == len(rolling_dim) == 4
    np.testing.assert_allclose(solref, rolling_solref)
    np.testing.assert_allclose(solimp, rolling_solimp)


def test_a_rollout_from_a_state_saved_in_the_skid_continues_the_run_exactly():
    """A rear-end crash at 5 m/s closing: the skid's model settings and forces follow the state,
    so a run split after the release is the whole run, and a run from the start after it, too."""
    drives, at_speed = [_line(0.0, 10.0), _line(SEDAN.length_m + 5.0, 5.0)], LeadIn(initial_speed_m_s=20.0, settle_s=0.5)
    world = World([WorldVehicle(name, SEDAN, reference_for(t, SEDAN, at_speed, DT_S)) for name, t in zip(("striker", "lead"), drives)])
    start = world.start_state([10.0, 5.0])
    whole = rollout(world, start, [PDServo(world, [0, 1], 0.1)], world.end_s)
    contact_s = whole.drives[0].t_s[whole.drives[0].released][0]
    first = rollout(world, start, [PDServo(world, [0, 1], 0.1)], contact_s + 0.3)
    assert world.skid.on.all()
    rest = rollout(world, first.state, [PDServo(world, [0, 1], 0.1)], world.end_s)
    again = rollout(world, start, [PDServo(world, [0, 1], 0.1)], world.end_s)
    for w, a, b, c in zip(whole.drives, first.drives, rest.drives, again.drives):
        for field in ("x", "y", "yaw", "speed"):
            np.testing.assert_array_equal(np.concatenate([getattr(a, field), getattr(b, field)]), getattr(w, field))
            np.testing.assert_array_equal(getattr(c, field), getattr(w, field))
