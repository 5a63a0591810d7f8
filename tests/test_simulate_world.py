"""Many vehicles in one world compiled once, rollouts from saved states, controllers over arrays."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from stages.scene import ObstacleSpec
from stages.simulate import synthetic
from stages.simulate.fleet import VehicleStates
from stages.simulate.leadin import LeadIn
from stages.simulate.metrics import errors_against
from stages.simulate.presets import PRESETS
from stages.simulate.rollout import rollout
from stages.simulate.servo import PDServo
from stages.simulate.simulation import reference_for
from stages.simulate.stanley import Stanley
from stages.simulate.vehicle import SHELL_BITS
from stages.simulate.world import (
    DEFAULT_CONTROL_RATE_HZ,
    DEFAULT_TIMESTEP_S,
    MEMORY_SLOTS,
    World,
    WorldVehicle,
    physics_steps_per_control,
)
from stages.trajectory import Trajectory

DT_S = physics_steps_per_control(DEFAULT_TIMESTEP_S, DEFAULT_CONTROL_RATE_HZ) * DEFAULT_TIMESTEP_S


def _shifted(traj: Trajectory, dy_m: float) -> Trajectory:
    return Trajectory(traj.t_s, traj.x, traj.y + dy_m, traj.z, traj.yaw, traj.speed)


# three presets on a straight and two curves, 40 m apart so they never meet
DRIVES = {
    "sedan": _shifted(synthetic.straight(10.0, 5.0), 0.0),
    "suv": _shifted(synthetic.circle(20.0, 9.0, 5.0), 40.0),
    "van": _shifted(synthetic.s_curve(25.0, 8.0, 5.0), -40.0),
}


def _world(obstacles=()) -> World:
    vehicles = [WorldVehicle(p, PRESETS[p], reference_for(t, PRESETS[p], LeadIn(), DT_S)) for p, t in DRIVES.items()]
    return World(vehicles, obstacles)


@pytest.fixture(scope="module")
def world() -> World:
    return _world()


def _controllers(world: World):
    return [PDServo(world, [0, 2], 0.1), Stanley(world, [1], 0.1)]


def test_three_vehicles_compile_once_and_each_follows_its_reference(world, monkeypatch):
    compiled = []
    monkeypatch.setattr(mujoco.MjModel, "from_xml_string", lambda *a, **k: compiled.append(a))
    model = world.model
    start = world.start_state([0.0, 0.0, 0.0])
    servo_run = rollout(world, start, [PDServo(world, [0, 1, 2], 0.1)], world.end_s)
    mixed_run = rollout(world, start, _controllers(world), world.end_s)
    assert compiled == [] and world.model is model  # both rollouts ran on the one compiled model
    for run in (servo_run, mixed_run):
        assert not run.diverged
        for drive, traj in zip(run.drives, DRIVES.values()):
            errors = errors_against(drive, traj)
            assert errors.rms_m <= 0.03 and errors.max_m <= 0.06 and errors.timing_max_s <= 0.01
            assert 0.0 < drive.penetration_m.max() <= 0.002


def test_vehicles_with_shorter_lead_ins_wait_on_the_common_clock(world):
    starts = [v.reference.t_s[0] for v in world.vehicles]
    assert world.t0_s == min(starts) and len(set(starts)) == 3  # the lead-ins differ with the start speed
    run = rollout(world, world.start_state([0.0, 0.0, 0.0]), _controllers(world), world.end_s)
    for drive, first_t_s in zip(run.drives, starts):
        waiting = drive.t_s < first_t_s
        assert np.abs(drive.speed[waiting]).max(initial=0.0) < 0.01  # held at its start by the brakes
        assert drive.t_s[-1] == pytest.approx(0.0 + 5.0, abs=DT_S)  # every input ends at 5 s


def test_a_rollout_from_a_state_saved_midway_continues_the_run_exactly(world):
    start = world.start_state([0.0, 0.0, 0.0])
    whole = rollout(world, start, _controllers(world), world.end_s)
    first = rollout(world, start, _controllers(world), 2.5)  # in the curves, integrators wound up
    assert np.abs(first.state).max() > 0
    rest = rollout(world, first.state, _controllers(world), world.end_s)
    for w, a, b in zip(whole.drives, first.drives, rest.drives):
        for field in ("t_s", "x", "y", "z", "speed", "yaw_rate_rad_s", "steer_rad", "torque_nm", "penetration_m"):
            np.testing.assert_array_equal(np.concatenate([getattr(a, field), getattr(b, field)]), getattr(w, field))
    np.testing.assert_array_equal(rest.state, whole.state)


@pytest.mark.parametrize("field, column", [("qpos", 0), ("qvel", 0)], ids=["position", "speed"])
def test_reading_the_states_tells_a_non_finite_position_or_speed(world, field, column):
    """What ends a rollout as diverged: a vehicle's x or its speed (from the velocity) not finite."""
    data = mujoco.MjData(world.model)
    world.load_state(data, world.start_state([0.0, 3.0, 0.0]))
    states = np.empty((6, len(world)))
    assert world.fleet.read_states(data, states)
    np.testing.assert_array_equal(states[:3], data.qpos[world.fleet.pose_qpos[:, :3]].T)  # x, y, z as placed
    assert states[4, 1] == pytest.approx(3.0, abs=0.05)
    addresses = world.fleet.pose_qpos if field == "qpos" else world.fleet.root_dofs
    getattr(data, field)[addresses[2, column]] = np.nan
    assert not world.fleet.read_states(data, states)


def _states_at(run, i: int) -> VehicleStates:
    return VehicleStates(*(np.array([getattr(d, f)[i] for d in run.drives]) for f in ("x", "y", "z", "yaw", "speed")),
                         np.array([d.yaw_rate_rad_s[i] for d in run.drives]))  # fmt: skip


@pytest.mark.parametrize("make", [PDServo, Stanley], ids=["pd_servo", "stanley"])
def test_a_controller_over_arrays_commands_as_each_vehicle_alone(world, make):
    run = rollout(world, world.start_state([0.0, 0.0, 0.0]), _controllers(world), world.end_s)
    together = make(world, [0, 1, 2], 0.1)
    alone = [make(world, [v], 0.1) for v in range(3)]
    rng = np.random.default_rng(1)
    for k in range(0, len(run.drives[0].t_s), 97):
        s = _states_at(run, k)
        memory = rng.uniform(-0.05, 0.05, (MEMORY_SLOTS, 3))
        cmd = together.command(k, s, together_memory := memory.copy())
        for v, ctl in enumerate(alone):
            own_memory = memory[:, [v]].copy()
            one = ctl.command(k, VehicleStates(*(a[[v]] for a in s)), own_memory)
            for got, want in zip(cmd, one):
                assert got[v] == want[0]
            np.testing.assert_array_equal(together_memory[:, v], own_memory[:, 0])


def test_obstacles_stand_where_the_scene_puts_them_and_meet_only_vehicle_shells():
    box = ObstacleSpec("barrier", (30.0, 3.0, 0.0), (2.0, 0.5, 1.2), "box", 90.0)
    pole = ObstacleSpec("pole", (15.0, -3.0, 0.0), (0.3, 0.3, 4.0), "cylinder")
    world = _world([box, pole])
    data = mujoco.MjData(world.model)
    mujoco.mj_forward(world.model, data)
    barrier, post = data.geom("obstacle/barrier"), data.geom("obstacle/pole")
    assert barrier.xpos == pytest.approx([30.0, 3.0, 0.6]) and post.xpos == pytest.approx([15.0, -3.0, 2.0])
    assert world.model.geom("obstacle/barrier").size == pytest.approx([1.0, 0.25, 0.6])
    assert barrier.xmat.reshape(3, 3)[:, 0] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)  # long side along y
    assert world.model.geom("obstacle/pole").size[:2] == pytest.approx([0.15, 2.0])
    for geom in ("obstacle/barrier", "obstacle/pole"):
        g = world.model.geom(geom)
        assert g.contype[0] == g.conaffinity[0] == SHELL_BITS
        assert world.tyre_vehicle[g.id] == -1


def test_a_world_without_vehicles_or_with_a_name_twice_is_refused(world):
    with pytest.raises(ValueError, match="distinct names"):
        World([])
    with pytest.raises(ValueError, match="distinct names"):
        World([world.vehicles[0], world.vehicles[0]])


def test_a_reference_off_the_worlds_clock_is_refused():
    traj = synthetic.straight(10.0, 2.0)
    late = Trajectory(traj.t_s + DT_S / 2, traj.x, traj.y, traj.z, traj.yaw, traj.speed)
    sedan = PRESETS["sedan"]
    vehicles = [WorldVehicle(f"car{i}", sedan, reference_for(_shifted(t, 10.0 * i), sedan, LeadIn(), DT_S))
                for i, t in enumerate((traj, late))]  # fmt: skip
    with pytest.raises(ValueError, match="car1.*clock"):
        World(vehicles)


def test_capsule_gaps_are_the_segments_closest_distances():
    from stages.simulate.world import capsule_gap_m

    p = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    u = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])
    q = np.array([[0.0, 3.0], [3.0, 0.5], [0.0, 2.0]])
    v = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])  # parallel 3 apart; a T 2 past the end; two points
    assert capsule_gap_m(p, u, q, v) == pytest.approx([3.0, 2.0, 2.0])
    crossing = capsule_gap_m(np.zeros((1, 2)), np.array([[1.0, 1.0]]), np.zeros((1, 2)), np.array([[1.0, -1.0]]))
    assert crossing == pytest.approx([0.0])


def test_cars_in_neighbouring_lanes_are_not_near_a_crash_but_nose_to_tail_they_are():
    sedan = PRESETS["sedan"]
    lanes = [DRIVES["sedan"], _shifted(DRIVES["sedan"], 3.5)]
    queue = [DRIVES["sedan"], _ahead(DRIVES["sedan"], sedan.length_m + 0.5)]
    for paths, near in ((lanes, False), (queue, True)):
        world = World([WorldVehicle(f"car{i}", sedan, reference_for(t, sedan, LeadIn(), DT_S)) for i, t in enumerate(paths)])
        data = mujoco.MjData(world.model)
        world.load_state(data, world.start_state([0.0, 0.0]))
        assert world.near_crash(data).tolist() == [near, near]


def test_the_crash_watch_skips_the_steps_in_which_no_body_can_come_near():
    """At MAX_CLOSING_M_S a gap of NEAR_CRASH_M + d metres needs d / (100 m/s x 10 ms) steps to
    close (the capsules round the cars overhang each end by half a width)."""
    from stages.simulate.world import LOOK_AHEAD_M, MAX_CLOSING_M_S, NEAR_CRASH_M

    sedan = PRESETS["sedan"]
    for spare_m in (0.5, 3.0, 50.0):
        nose_to_tail_m = sedan.width_m + NEAR_CRASH_M + spare_m
        paths = [DRIVES["sedan"], _ahead(DRIVES["sedan"], sedan.length_m + nose_to_tail_m)]
        world = World([WorldVehicle(f"car{i}", sedan, reference_for(t, sedan, LeadIn(), DT_S)) for i, t in enumerate(paths)])
        data = mujoco.MjData(world.model)
        world.load_state(data, world.start_state([0.0, 0.0]))
        near, clear_steps = world.crash_watch(data)
        assert near.tolist() == [False, False]
        expected = 1 + int(min(spare_m, LOOK_AHEAD_M) / (MAX_CLOSING_M_S * world.dt_s))
        assert abs(clear_steps - expected) <= 1  # the shells' exact gap: their corners and the settled pose


def _ahead(traj, x_m):
    return Trajectory(traj.t_s, traj.x + x_m, traj.y, traj.z, traj.yaw, traj.speed)


def test_a_vehicles_crash_bodies_join_the_broadphase_when_its_input_starts():
    """MuJoCo's broadphase admits bodies by their own bits: they follow the crash geoms' bits."""
    refs = {p: reference_for(t, PRESETS[p], LeadIn(), DT_S) for p, t in DRIVES.items()}
    world = World([WorldVehicle(p, PRESETS[p], r, float(r.t_s[0]) + 1.0 * k) for k, (p, r) in enumerate(refs.items())])
    bodies = np.array([[world.model.body(f"{v.name}/{part}").id for part in ("chassis", "bumper_front_centre")] for v in world.vehicles])
    k = int(np.median(world.collides_from_step))
    world.set_collisions(k)
    started = (world.collides_from_step <= k)[:, None]
    assert started.any() and not started.all()
    expected = np.broadcast_to(np.where(started, SHELL_BITS, 0), bodies.shape)
    assert (world.model.body_contype[bodies] == expected).all() and (world.model.body_conaffinity[bodies] == expected).all()
    world.set_collisions(int(world.collides_from_step.max()))
    assert (world.model.body_contype[bodies] == SHELL_BITS).all()
    assert world.model.body_contype[world.model.body(f"{world.vehicles[0].name}/fl_wheel").id] != 0  # tyres always meet the ground
