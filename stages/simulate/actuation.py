"""What every controller shares: the longitudinal feed-forward, the standstill hold, and the limits.

Each controller decides a steering angle and a driving force; this module turns them into what the
car can do: the force becomes a wheel torque (driving the front wheels, braking all four) within
the preset's limits, the steering angle is held
within the preset's angle and rate limits, and a stopped reference is held with the brakes.

A grip governor keeps a car that has fallen behind on an infeasible stretch from doing worse: it
never drives faster than the tyres can carry through the curve it is steering
(``v^2 * tan(steer) / wheelbase <= usable grip``); a feasible input never reaches that speed. The
optimiser may raise its threshold on a segment (the reference's ``governor_share``), so that the
car keeps its speed and runs wide rather than falling behind. The steering itself stops at the
angle whose curve the tyres' full grip carries at the car's speed: beyond it the front tyres only
scrub, and a pursuit that kept turning at every lateral error slid the car out (the stress set's
80 km/h lane change: 37.6 m worst deviation without the stop, 17.7 m with it; the sample clips'
drives never reach it).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from stages.simulate.compiled import compiled
from stages.simulate.feasibility import USABLE_GRIP
from stages.simulate.presets import VehiclePreset, preset_array
from stages.simulate.reference import Reference
from stages.simulate.vehicle import (
    DRIVEN_WHEELS,
    GRAVITY_M_S2,
    effective_mass_kg,
    max_bicycle_steer_rad,
    max_brake_torques_nm,
)
from stages.simulate.world import World, WorldVehicle

STOPPED_M_S = 0.05
"""A reference slower than this is standing still."""
HOLD_BELOW_M_S = 0.3
"""The brakes take over holding a stopped reference once the car is slower than this."""
GOVERNOR_GAIN_1_S = 2.0
"""How hard the grip governor brakes per m/s over the grip-limited speed (force per kg)."""
STEER_SLOT = 0
"""The row of a controller's memory that holds the rate-limited steering angle."""


@compiled
def clamp(value, low, high):
    """``value`` limited to ``[low, high]`` (floats, or element-wise)."""
    return np.minimum(np.maximum(value, low), high)


class Commands(NamedTuple):
    """What the controllers ask of their vehicles, one entry a vehicle."""

    steer_rad: np.ndarray
    """Bicycle (front-axle centre) angle, > 0 turning left."""
    wheel_torque_nm: np.ndarray
    """Summed over the wheels: > 0 drives (the front wheels), < 0 brakes (every wheel)."""
    hold: np.ndarray
    """Hold the car with the full brake."""


def feedforward_force_n(ref: Reference, p: VehiclePreset) -> np.ndarray:
    """Per sample, the force that makes the car follow the reference's speed with no error.

    Inertia of the car and its spinning wheels times the reference acceleration, plus the rolling
    resistance while moving and the slope's share of gravity.
    """
    moving = ref.speed > STOPPED_M_S
    rolling = p.rolling_resistance * p.mass_kg * GRAVITY_M_S2 * moving
    return effective_mass_kg(p) * ref.accel + rolling + p.mass_kg * GRAVITY_M_S2 * ref.grade


def standstill(ref: Reference, lookahead_s: float) -> np.ndarray:
    """Per sample, whether the reference stands still now and for the coming look-ahead."""
    stopped = ref.speed < STOPPED_M_S
    return stopped & stopped[ref.index_after(max(lookahead_s, ref.dt_s))]


@compiled
def along_track_error_m(ref_x, ref_y, ref_cos, ref_sin, x, y) -> np.ndarray:
    """How far the time-synchronised reference point lies ahead of the car at ``x, y`` along the reference.

    Measured along the reference's heading (not the car's), so a car that has slid off and
    points elsewhere still knows whether it is behind or ahead, and catches up.
    """
    return (ref_x - x) * ref_cos + (ref_y - y) * ref_sin


def governor_share(ref: Reference) -> np.ndarray:
    """Per reference sample, the grip governor's threshold over the usable grip (1: as the preset)."""
    return np.ones(len(ref)) if ref.governor_share is None else ref.governor_share


class Actuation:
    """Clamps the controllers' steering and force to what each vehicle's preset allows."""

    def __init__(self, presets: Sequence[VehiclePreset], dt_s: float):
        self.max_steer_rad = preset_array(presets, max_bicycle_steer_rad)
        self.max_steer_step_rad = preset_array(presets, lambda p: p.max_steer_rate_rad_s * dt_s)
        self.wheel_radius_m = preset_array(presets, "wheel_radius_m")
        self.max_drive_nm = preset_array(presets, lambda p: DRIVEN_WHEELS * p.max_drive_torque_nm)
        self.max_brake_nm = preset_array(presets, lambda p: max_brake_torques_nm(p).sum())
        self.mass_kg = preset_array(presets, "mass_kg")
        self.grip_m_s2 = preset_array(presets, lambda p: USABLE_GRIP * p.tyre_friction * GRAVITY_M_S2)
        self.full_grip_m_s2 = preset_array(presets, lambda p: p.tyre_friction * GRAVITY_M_S2)
        self.wheelbase_m = preset_array(presets, "wheelbase_m")
        self.limits = (self.max_steer_rad, self.max_steer_step_rad, self.wheelbase_m, self.full_grip_m_s2, self.mass_kg,
                       self.wheel_radius_m, self.max_brake_nm, self.max_drive_nm)  # fmt: skip
        """The preset arrays :func:`limited_commands` takes after the usable grip."""

    def command(self, steer_rad, force_n, hold_requested, speed_m_s, memory: np.ndarray, governor_share=1.0) -> Commands:
        """The commands within the limits; the steering angle reached is written to ``memory[STEER_SLOT]``."""
        return Commands(*limited_commands(
            steer_rad, force_n, hold_requested, speed_m_s, memory[STEER_SLOT], self.grip_m_s2 * governor_share, *self.limits
        ))  # fmt: skip


@compiled
def grip_steer_rad(wheelbase_m, full_grip_m_s2, speed_m_s):
    """The steering angle whose curve the tyres' full grip carries at ``speed_m_s``: turning
    further only scrubs the front tyres (and a pursuit that does so at speed slides the car)."""
    return np.arctan(wheelbase_m * full_grip_m_s2 / np.maximum(np.abs(speed_m_s), 1.0) ** 2)


@compiled
def grip_limited_force_n(wheelbase_m, grip_m_s2, mass_kg, force_n, speed_m_s, steer_rad):
    """``force_n``, or a braking force where a car is too fast for the curve it steers (one vehicle,
    floats; ``grip_m_s2`` the governor's: its usable grip times a share, above 1 letting the car
    run wide instead)."""
    curvature = np.abs(np.tan(steer_rad)) / wheelbase_m
    if not curvature * speed_m_s**2 > grip_m_s2:  # (NaN: not over)
        return force_n
    limit_m_s = np.sqrt(grip_m_s2 / curvature)
    return np.minimum(force_n, mass_kg * GOVERNOR_GAIN_1_S * (limit_m_s - speed_m_s))


@compiled
def limited_commands(steer_rad, force_n, hold_requested, speed_m_s, steer_memory, grip_m_s2, max_steer_rad,
                     max_steer_step_rad, wheelbase_m, full_grip_m_s2, mass_kg, wheel_radius_m, max_brake_nm,
                     max_drive_nm):
    """:meth:`Actuation.command` on the preset values, one entry a vehicle (``steer_memory`` updated in place)."""
    n = len(steer_rad)
    steer, torque, hold = np.empty(n), np.empty(n), np.empty(n, dtype=np.bool_)
    for i in range(n):
        limit = np.minimum(max_steer_rad[i], grip_steer_rad(wheelbase_m[i], full_grip_m_s2[i], speed_m_s[i]))
        step = clamp(steer_rad[i] - steer_memory[i], -max_steer_step_rad[i], max_steer_step_rad[i])
        steer[i] = steer_memory[i] = clamp(steer_memory[i] + step, -limit, limit)
        hold[i] = hold_requested[i] and np.abs(speed_m_s[i]) < HOLD_BELOW_M_S
        force = grip_limited_force_n(wheelbase_m[i], grip_m_s2[i], mass_kg[i], force_n[i], speed_m_s[i], steer[i])
        torque[i] = 0.0 if hold[i] else clamp(force * wheel_radius_m[i], -max_brake_nm[i], max_drive_nm[i])
    return steer, torque, hold


class GroupController:
    """What a controller of some of a world's vehicles holds: their indices and preset values, a
    table of per-step reference values on the world's clock (rows from :meth:`per_sample`), the
    reference's standstill flags, and the actuation limits."""

    def __init__(self, world: World, vehicles: Sequence[int], lookahead_s: float):
        self.vehicles = np.asarray(vehicles, dtype=int)
        presets = [world.vehicles[v].preset for v in self.vehicles]
        self.mass_kg = preset_array(presets, "mass_kg")
        self.wheelbase_m = preset_array(presets, "wheelbase_m")
        self.table = world.per_step(self.vehicles, self.per_sample)
        """(n_steps, rows, vehicles)."""
        self.hold = world.per_step(self.vehicles, lambda v: standstill(v.reference, lookahead_s)[None])[:, 0]
        self.governor_share = world.per_step(self.vehicles, lambda v: governor_share(v.reference)[None])[:, 0]
        """(n_steps, vehicles): the grip governor's threshold over the usable grip (the optimiser's)."""
        self.actuation = Actuation(presets, world.dt_s)

    def per_sample(self, vehicle: WorldVehicle) -> np.ndarray:
        """The rows of :attr:`table` over one vehicle's reference samples."""
        raise NotImplementedError
