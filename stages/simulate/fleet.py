"""The vehicles of a compiled world as arrays: every state read and every command applied at once.

:class:`Fleet` gathers the joint and actuator addresses of a world's vehicles (built by
:mod:`vehicle`) into arrays with one row a vehicle, so that reading every vehicle's state and
applying every vehicle's commands is one call, whatever the number of vehicles. The arithmetic of
both is compiled (:mod:`compiled`): it runs once a control step on a handful of numbers a vehicle.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import mujoco
import numpy as np

from stages.simulate.compiled import compiled
from stages.simulate.presets import UPRIGHT_MASS_KG, VehiclePreset, preset_array
from stages.simulate.vehicle import (
    ABS_GRIP_SHARE,
    CORNERS,
    DRIVEN_WHEELS,
    FRONT,
    GRAVITY_M_S2,
    BrakeMode,
    brake_shares,
    max_brake_torques_nm,
    rolling_resistance_nm,
)


class VehicleStates(NamedTuple):
    """The reference points' pose and motion, one entry a vehicle (world frame, SI units)."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    """Forward speed (m/s), negative when rolling backwards."""
    yaw_rate: np.ndarray


@compiled
def ackermann_angles(steer_rad, wheelbase_m, track_m):
    """Left and right road-wheel angles whose axes meet on the rear axle for a bicycle angle (floats)."""
    if np.abs(steer_rad) < 1e-9:
        return 0.0, 0.0
    turn_radius = wheelbase_m / np.tan(steer_rad)  # signed: > 0 turning left
    return np.arctan(wheelbase_m / (turn_radius - track_m / 2)), np.arctan(wheelbase_m / (turn_radius + track_m / 2))


class Fleet:
    """The vehicles of a compiled world, their joint and actuator addresses gathered into arrays.

    ``prefixes`` are the names the vehicles' MJCF was built with; ``brakes`` is how every
    vehicle's brakes work (:data:`vehicle.BrakeMode`).
    """

    def __init__(
        self, model: mujoco.MjModel, prefixes: Sequence[str], presets: Sequence[VehiclePreset], brakes: BrakeMode = "abs"
    ):
        self.model = model
        self.abs = brakes == "abs"
        root = [model.joint(f"{name}root") for name in prefixes]
        self.pose_qpos = np.array([j.qposadr[0] for j in root])[:, None] + np.arange(7)
        """(n, 7): the free joints' position and orientation quaternion in ``qpos``."""
        self.root_dofs = np.array([j.dofadr[0] for j in root])[:, None] + np.arange(6)
        """(n, 6): the free joints' world-frame linear and body-frame angular velocity in ``qvel``."""
        self.spin_dofs = np.array([[model.joint(f"{name}{c}_spin").dofadr[0] for c in CORNERS] for name in prefixes])
        susp = [[model.joint(f"{name}{c}_susp") for c in CORNERS] for name in prefixes]
        self.susp_qpos = np.array([[j.qposadr[0] for j in row] for row in susp])
        self.susp_dofs = np.array([[j.dofadr[0] for j in row] for row in susp])
        self.susp_stiffness_n_m = model.jnt_stiffness[[[j.id for j in row] for row in susp]]
        self.susp_springref_m = model.qpos_spring[self.susp_qpos]
        self.susp_damping_ns_m = model.dof_damping[self.susp_dofs]
        self.steer_act = np.array([[model.actuator(f"{name}{c}_steer").id for c in FRONT] for name in prefixes])
        self.drive_act = np.array([[model.actuator(f"{name}{c}_drive").id for c in FRONT] for name in prefixes])
        self.tyre_geoms = np.array([[model.geom(f"{name}{c}_tyre").id for c in CORNERS] for name in prefixes])
        self.wheelbase_m, self.track_m, self.wheel_radius_m, self.max_drive_nm = (
            preset_array(presets, f) for f in ("wheelbase_m", "track_m", "wheel_radius_m", "max_drive_torque_nm")
        )
        self.rolling_resistance_nm = preset_array(presets, rolling_resistance_nm)
        self.brake_shares = np.array([brake_shares(p) for p in presets]).reshape(-1, 4)
        self.max_brake_nm = np.array([max_brake_torques_nm(p) for p in presets]).reshape(-1, 4)
        """(n, 4): each wheel's brake torque limit."""
        self.unsprung_weight_n = preset_array(presets, lambda p: (p.wheel_mass_kg + UPRIGHT_MASS_KG) * GRAVITY_M_S2)
        self.abs_torque_per_load_m = preset_array(presets, lambda p: ABS_GRIP_SHARE * p.tyre_friction * p.wheel_radius_m)

    def spawn(self, data: mujoco.MjData, x, y, z, yaw, speed, vehicles=slice(None)) -> None:
        """Place ``vehicles`` (default all) at poses moving forward at ``speed``, wheels spinning to match."""
        zero = np.zeros_like(yaw)
        data.qpos[self.pose_qpos[vehicles]] = np.stack([x, y, z, np.cos(yaw / 2), zero, zero, np.sin(yaw / 2)], axis=-1)
        data.qvel[self.root_dofs[vehicles]] = np.stack(
            [speed * np.cos(yaw), speed * np.sin(yaw), zero, zero, zero, zero], axis=-1
        )
        data.qvel[self.spin_dofs[vehicles]] = np.reshape(speed / self.wheel_radius_m[vehicles], (-1, 1))

    def state_array(self, data: mujoco.MjData) -> np.ndarray:
        """(6, n): the rows of :class:`VehicleStates`."""
        states = np.empty((6, len(self.pose_qpos)))
        self.read_states(data, states)
        return states

    def read_states(self, data: mujoco.MjData, states: np.ndarray) -> bool:
        """Fill ``states`` (6, n) as :meth:`state_array`; whether every position and speed is finite
        (False: the physics diverged)."""
        return reference_states(data.qpos, data.qvel, self.pose_qpos, self.root_dofs, states)

    def states(self, data: mujoco.MjData) -> VehicleStates:
        return VehicleStates(*self.state_array(data))

    def wheel_loads_n(self, data: mujoco.MjData) -> np.ndarray:
        """(n, 4): each tyre's normal force, from its suspension's spring and damper and the unsprung weight.

        The suspension carries all the load the chassis puts on a wheel, so its deflection tells the
        load transfer of braking and cornering without reading the contacts.
        """
        return tyre_loads_n(data.qpos, data.qvel, *self._suspension())

    def _suspension(self) -> tuple[np.ndarray, ...]:
        return (self.susp_qpos, self.susp_dofs, self.susp_stiffness_n_m, self.susp_springref_m, self.susp_damping_ns_m,
                self.unsprung_weight_n)  # fmt: skip

    def apply(self, data: mujoco.MjData, steer_rad, wheel_torque_nm, hold) -> None:
        """Steer (bicycle angles, split by Ackermann), drive the front wheels and brake all four.

        ``wheel_torque_nm`` is summed over the wheels: a positive torque drives through the front
        motors, half each; a negative one brakes, split over the wheels by the preset's
        ``brake_front_share``. A brake is dry friction on the wheel's rolling hinge (MuJoCo's joint
        friction loss, a constraint): it opposes rotation up to its torque, stops the wheel and
        never spins it backwards, so it also holds a standstill without creep (``hold`` applies
        every wheel's full brake, past any ABS: it holds a car at rest, and locks the wheels of a
        car released at a crash). With ABS a wheel's brake is at most ABS_GRIP_SHARE of its
        normal force x friction x radius, so it keeps rolling; locked brakes apply what is asked.
        The brake is a model parameter, so every control step sets it anew before stepping.
        Floats are taken for a fleet of one.
        """
        steer, torque = (np.asarray(v, dtype=float).reshape(-1) for v in (steer_rad, wheel_torque_nm))
        apply_commands(
            data.ctrl, self.model.dof_frictionloss, data.qpos, data.qvel, steer, torque,
            np.asarray(hold, dtype=bool).reshape(-1), self.steer_act, self.drive_act, self.spin_dofs, self.wheelbase_m,
            self.track_m, self.max_drive_nm, self.brake_shares, self.max_brake_nm, self.rolling_resistance_nm,
            self.abs, self.abs_torque_per_load_m, *self._suspension(),
        )  # fmt: skip


@compiled
def reference_states(qpos, qvel, pose_qpos, root_dofs, states):
    """:meth:`Fleet.read_states` on ``qpos`` and ``qvel``: the yaw is the Z-Y-X one of the free
    joint's quaternion, the speed the world velocity along it."""
    finite = True
    for i, (q, v) in enumerate(zip(pose_qpos, root_dofs)):
        qw, qx, qy, qz = qpos[q[3]], qpos[q[4]], qpos[q[5]], qpos[q[6]]
        yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        speed = qvel[v[0]] * np.cos(yaw) + qvel[v[1]] * np.sin(yaw)
        states[0, i], states[1, i], states[2, i] = qpos[q[0]], qpos[q[1]], qpos[q[2]]
        states[3, i], states[4, i], states[5, i] = yaw, speed, qvel[v[5]]
        finite = finite and np.isfinite(states[0, i]) and np.isfinite(speed)
    return finite


@compiled
def tyre_loads_n(qpos, qvel, susp_qpos, susp_dofs, stiffness_n_m, springref_m, damping_ns_m, unsprung_weight_n):
    """(n, 4): :meth:`Fleet.wheel_loads_n` from ``qpos`` and ``qvel``."""
    loads = np.empty(susp_qpos.shape)
    for i in range(len(susp_qpos)):
        for wheel, (q, dof) in enumerate(zip(susp_qpos[i], susp_dofs[i])):
            spring = stiffness_n_m[i, wheel] * (qpos[q] - springref_m[i, wheel]) + damping_ns_m[i, wheel] * qvel[dof]
            loads[i, wheel] = np.maximum(spring + unsprung_weight_n[i], 0.0)
    return loads


@compiled
def apply_commands(ctrl, frictionloss, qpos, qvel, steer_rad, wheel_torque_nm, hold, steer_act, drive_act, spin_dofs,
                   wheelbase_m, track_m, max_drive_nm, brake_shares, max_brake_nm, rolling_resistance_nm, abs_brakes,
                   abs_torque_per_load_m, *suspension):
    """:meth:`Fleet.apply`: the steering actuators' and drive motors' controls into ``ctrl``, each
    wheel's brake (and rolling resistance) into the model's ``frictionloss``."""
    loads_n = tyre_loads_n(qpos, qvel, *suspension)
    for i, torque in enumerate(wheel_torque_nm):
        ctrl[steer_act[i, 0]], ctrl[steer_act[i, 1]] = ackermann_angles(steer_rad[i], wheelbase_m[i], track_m[i])
        drive = np.minimum(np.maximum(torque, 0.0) / DRIVEN_WHEELS, max_drive_nm[i])
        for motor in drive_act[i]:
            ctrl[motor] = 0.0 if hold[i] else drive
        for wheel, dof in enumerate(spin_dofs[i]):
            brake = np.minimum(np.maximum(-torque, 0.0) * brake_shares[i, wheel], max_brake_nm[i, wheel])
            if abs_brakes:
                brake = np.minimum(brake, abs_torque_per_load_m[i] * loads_n[i, wheel])
            frictionloss[dof] = rolling_resistance_nm[i] + (max_brake_nm[i, wheel] if hold[i] else brake)
