"""What every controller shares: the longitudinal feed-forward, the standstill hold, and the limits.

Each controller decides a steering angle and a driving force; this module turns them into what the
car can do: the force becomes a torque on each driven (front) wheel, the steering angle is held
within the preset's angle and rate limits, and a stopped reference is held with the brakes.

A grip governor keeps a car that has fallen behind on an infeasible stretch from doing worse: it
never drives faster than the tyres can carry through the curve it is steering
(``v^2 * tan(steer) / wheelbase <= usable grip``); a feasible input never reaches that speed.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from stages.simulate.feasibility import USABLE_GRIP
from stages.simulate.presets import VehiclePreset
from stages.simulate.reference import Reference
from stages.simulate.vehicle import GRAVITY_M_S2, VehicleState, effective_mass_kg, max_bicycle_steer_rad

STOPPED_M_S = 0.05
"""A reference slower than this is standing still."""
HOLD_BELOW_M_S = 0.3
"""The brakes take over holding a stopped reference once the car is slower than this."""
DRIVEN_WHEELS = 2
GOVERNOR_GAIN_1_S = 2.0
"""How hard the grip governor brakes per m/s over the grip-limited speed (force per kg)."""


class Command(NamedTuple):
    steer_rad: float
    """Bicycle (front-axle centre) angle, > 0 turning left."""
    wheel_torque_nm: float
    """Per driven wheel: > 0 drives, < 0 brakes."""
    hold: bool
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


def along_track_error_m(ref_x: float, ref_y: float, ref_cos: float, ref_sin: float, s: VehicleState) -> float:
    """How far the time-synchronised reference point lies ahead of the car along the reference.

    Measured along the reference's heading (not the car's), so a car that has slid off and
    points elsewhere still knows whether it is behind or ahead, and catches up.
    """
    return (ref_x - s.x) * ref_cos + (ref_y - s.y) * ref_sin


class Actuation:
    """Clamps a controller's steering and force to what the preset allows."""

    def __init__(self, p: VehiclePreset, dt_s: float):
        self.max_steer_rad = max_bicycle_steer_rad(p)
        self.max_steer_step_rad = p.max_steer_rate_rad_s * dt_s
        self.force_to_wheel_torque = p.wheel_radius_m / DRIVEN_WHEELS
        self.max_drive_nm = p.max_drive_torque_nm
        self.max_brake_nm = p.max_brake_torque_nm
        self.mass_kg = p.mass_kg
        self.grip_m_s2 = USABLE_GRIP * p.tyre_friction * GRAVITY_M_S2
        self.wheelbase_m = p.wheelbase_m
        self.steer_rad = 0.0

    def grip_limited_force_n(self, force_n: float, speed_m_s: float) -> float:
        """``force_n``, or a braking force if the car is too fast for the curve it steers."""
        curvature = abs(math.tan(self.steer_rad)) / self.wheelbase_m
        if curvature * speed_m_s**2 <= self.grip_m_s2:
            return force_n
        limit_m_s = math.sqrt(self.grip_m_s2 / curvature)
        return min(force_n, self.mass_kg * GOVERNOR_GAIN_1_S * (limit_m_s - speed_m_s))

    def command(self, steer_rad: float, force_n: float, hold_requested: bool, speed_m_s: float) -> Command:
        step = min(max(steer_rad - self.steer_rad, -self.max_steer_step_rad), self.max_steer_step_rad)
        self.steer_rad = min(max(self.steer_rad + step, -self.max_steer_rad), self.max_steer_rad)
        hold = hold_requested and abs(speed_m_s) < HOLD_BELOW_M_S
        force_n = self.grip_limited_force_n(force_n, speed_m_s)
        torque = min(max(force_n * self.force_to_wheel_torque, -self.max_brake_nm), self.max_drive_nm)
        return Command(self.steer_rad, 0.0 if hold else torque, hold)
