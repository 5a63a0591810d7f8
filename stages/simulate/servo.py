"""The PD servo (paper section 4.1, eq. 1 and eq. 2), with the terms that put the car on time.

Each control step the servo looks ``lookahead_s`` ahead on the reference (the paper: three frames).

Drive and brake, eq. 1: ``tau = k * (P_t - P_c) / R_w``, with P_t the reference point one
look-ahead ahead and P_c the car, measured along the reference's heading (on track the car's own;
off track it still tells a car that slid out whether it is behind). Terms beyond the paper's, each
needed to be at the right place at the right time rather than only on the path:

* damping: the distance the car covers in the look-ahead ``T`` at its own speed (and the
  reference's acceleration) is subtracted from ``P_t - P_c`` (without it an on-time car would be
  pushed by ``k * v * T``; without the acceleration it would lag ``a * T^2 / 2`` when braking),
  plus a damping term on the time-synchronised speed error; together
  ``k * (e + T * (v_ref - v)) + c * (v_ref - v)``, a PD on the along-track error ``e``;
* feed-forward: the force that follows the reference's own acceleration, rolling resistance and
  slope with no error (:func:`actuation.feedforward_force_n`), so feedback only corrects;
* timing: an integral of the along-track error ``e`` (clamped against wind-up), which removes the
  steady lag any model mismatch leaves.

The gains are per unit mass, so one set serves every preset. One servo drives any number of vehicles
of a world at once: every quantity is an array with one entry a vehicle, and the per-step reference
values are laid on the world's clock once, so a control step only indexes a table.

Steering, eq. 2: ``D = d_up . (u x d_fw)``, ``theta_D = acos(u . d_fw / |u| |d_fw|)`` with ``u``
from the car's front-axle centre to the target point on the front-axle path (see
:mod:`reference`); the front wheels turn by ``theta_D``, to the right if ``D > 0``, to the left if
``D < 0``. A front axle whose wheels point at a target ``l`` ahead closes its lateral error with
time constant ``l / v``. Beyond the paper: the look-ahead distance is at least ``min_lookahead_m``
(at walking pace a target 0.1 s ahead is centimetres away and the angle to it is noise), and the
reference's own chord-to-tangent angle is subtracted, which is the curvature feed-forward: a car
exactly on a curved path then steers the path's curvature instead of cutting inside it. And an
integral of the reference point's cross-track error turns the wheels a little further: in a
sustained turn the rear tyres creep sideways, so a front axle exactly on its path leaves the rear
axle a few centimetres outside the input.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import NonNegativeFloat, PositiveFloat

from stages.config import stage_config
from stages.geometry import wrap_angle
from stages.simulate.actuation import (
    STEER_SLOT,
    Commands,
    GroupController,
    along_track_error_m,
    clamp,
    feedforward_force_n,
    limited_commands,
)
from stages.simulate.compiled import compiled
from stages.simulate.fleet import VehicleStates
from stages.simulate.world import World, WorldVehicle

TIMING_SLOT, CROSS_TRACK_SLOT = 1, 2
"""Rows of the controller memory holding the integrated along-track and cross-track errors (m s)."""


@stage_config
class ServoGains:
    """Gains of the PD servo (per unit mass, so one set serves every preset)."""

    position_gain_1_s2: PositiveFloat = 25.0
    """k / m of eq. 1: force per kg per metre of along-track error."""
    damping_gain_1_s: NonNegativeFloat = 7.5
    """Force per kg per m/s of speed error, on top of k * lookahead."""
    timing_gain_1_s3: NonNegativeFloat = 20.0
    """Force per kg per metre-second of integrated along-track error (0: no integral term)."""
    timing_limit_m_s: NonNegativeFloat = 0.5
    """The integrated along-track error is clamped to +-this (anti-wind-up)."""
    min_lookahead_m: PositiveFloat = 1.0
    """The steering target is at least this far ahead along the front-axle path."""
    cross_track_gain_rad_m_s: NonNegativeFloat = 0.5
    """Steering per metre-second of the reference point's integrated cross-track error (0: none)."""
    cross_track_limit_m_s: NonNegativeFloat = 0.1
    """The integrated cross-track error is clamped to +-this (anti-wind-up)."""


class PDServo(GroupController):
    """The PD servo on the ``vehicles`` (indices) of ``world``; :meth:`command` acts once per control step."""

    def __init__(self, world: World, vehicles: Sequence[int], lookahead_s: float, gains: ServoGains = ServoGains()):
        self.g = gains
        self.lookahead_s = lookahead_s
        self.dt_s = world.dt_s
        super().__init__(world, vehicles, lookahead_s)
        self.governor_grip_m_s2 = self.actuation.grip_m_s2 * self.governor_share
        """(n_steps, vehicles): the grip governor's threshold at each step."""
        self.constants = (lookahead_s, self.dt_s, gains.position_gain_1_s2, gains.damping_gain_1_s, gains.timing_gain_1_s3,
                          gains.timing_limit_m_s, gains.cross_track_gain_rad_m_s, gains.cross_track_limit_m_s)  # fmt: skip
        """:func:`servo_commands`' arguments after the memory: the look-ahead, the step and the gains."""

    def per_sample(self, vehicle: WorldVehicle) -> np.ndarray:
        ref = vehicle.reference
        ahead = ref.index_after(self.lookahead_s)
        target_s = np.maximum(ref.front_s[ahead], ref.front_s + self.g.min_lookahead_m)
        front_tx, front_ty = ref.front_point_at(target_s)
        chord = np.arctan2(front_ty - ref.front_y, front_tx - ref.front_x)
        return np.stack([
            ref.x, ref.y, ref.speed, np.cos(ref.yaw), np.sin(ref.yaw), ref.x[ahead], ref.y[ahead], front_tx, front_ty,
            wrap_angle(chord - ref.front_heading), ref.accel * self.lookahead_s**2 / 2,
            feedforward_force_n(ref, vehicle.preset),
        ])  # fmt: skip

    def command(self, k: int, s: VehicleStates, memory: np.ndarray) -> Commands:
        """Commands at control step ``k``; ``memory`` (MEMORY_SLOTS rows, one column a vehicle) is updated."""
        return Commands(*servo_commands(
            self.table[k], self.hold[k], s.x, s.y, s.yaw, s.speed, memory, *self.constants, self.governor_grip_m_s2[k],
            *self.actuation.limits,
        ))  # fmt: skip


@compiled
def servo_commands(row, hold, x, y, yaw, speed, memory, lookahead_s, dt_s, position_gain_1_s2, damping_gain_1_s,
                   timing_gain_1_s3, timing_limit_m_s, cross_track_gain_rad_m_s, cross_track_limit_m_s, grip_m_s2,
                   *limits):
    """:meth:`PDServo.command` in one call: eq. 2 and eq. 1 on the step's ``row`` of the table, then
    the actuation limits (:func:`limited_commands`, ``limits`` as :attr:`Actuation.limits`); a held
    vehicle's timing integral restarts at zero. ``memory`` is updated in place."""
    _, _, wheelbase_m, _, mass_kg, _, _, _ = limits  # in the order of Actuation.limits
    for i in range(len(x)):
        if hold[i]:
            memory[TIMING_SLOT, i] = 0.0
    steer_rad = eq2_steer_rad(row, x, y, yaw, memory[CROSS_TRACK_SLOT], wheelbase_m, dt_s, cross_track_gain_rad_m_s,
                              cross_track_limit_m_s)  # fmt: skip
    force_n = eq1_drive_force_n(row, x, y, speed, memory[TIMING_SLOT], mass_kg, lookahead_s, dt_s, position_gain_1_s2,
                                damping_gain_1_s, timing_gain_1_s3, timing_limit_m_s)  # fmt: skip
    return limited_commands(steer_rad, force_n, hold, speed, memory[STEER_SLOT], grip_m_s2, *limits)


@compiled
def eq1_drive_force_n(row, x, y, speed, timing_memory, mass_kg, lookahead_s, dt_s, position_gain_1_s2,
                      damping_gain_1_s, timing_gain_1_s3, timing_limit_m_s):
    """Eq. 1 with damping, feed-forward and the timing integral (see the module docstring) on the
    step's ``row`` of the table, one column a vehicle (``timing_memory`` updated in place)."""
    force_n = np.empty(len(x))
    for i in range(len(x)):
        ref_x, ref_y, ref_v, c, sn = row[0, i], row[1, i], row[2, i], row[3, i], row[4, i]
        target_x, target_y, accel_travel_m, feedforward = row[5, i], row[6, i], row[10, i], row[11, i]
        to_target = (target_x - x[i]) * c + (target_y - y[i]) * sn
        e_look = to_target - speed[i] * lookahead_s - accel_travel_m
        e_now = along_track_error_m(ref_x, ref_y, c, sn, x[i], y[i])
        timing_memory[i] = clamp(timing_memory[i] + e_now * dt_s, -timing_limit_m_s, timing_limit_m_s)
        timing = timing_gain_1_s3 * timing_memory[i]
        feedback = position_gain_1_s2 * e_look + damping_gain_1_s * (ref_v - speed[i]) + timing
        force_n[i] = feedforward + mass_kg[i] * feedback
    return force_n


@compiled
def eq2_steer_rad(row, x, y, yaw, cross_track_memory, wheelbase_m, dt_s, cross_track_gain_rad_m_s,
                  cross_track_limit_m_s):
    """Eq. 2 towards the front-axle target, less the reference's own chord angle, plus the trim, on
    the step's ``row`` of the table, one column a vehicle (``cross_track_memory`` updated in place)."""
    steer_rad = np.empty(len(x))
    for i in range(len(x)):
        ref_x, ref_y, ref_cos, ref_sin = row[0, i], row[1, i], row[3, i], row[4, i]
        front_tx, front_ty, chord_bias = row[7, i], row[8, i], row[9, i]
        c, sn = np.cos(yaw[i]), np.sin(yaw[i])
        ux = front_tx - (x[i] + wheelbase_m[i] * c)
        uy = front_ty - (y[i] + wheelbase_m[i] * sn)
        turn_direction = ux * sn - uy * c  # D = d_up . (u x d_fw): > 0 turns right
        norm = np.hypot(ux, uy)
        theta = np.arccos(clamp((ux * c + uy * sn) / norm, -1.0, 1.0)) if norm > 0 else 0.0
        # cross-track error of the reference point, > 0 when the input lies left of the car
        cross = -(ref_x - x[i]) * ref_sin + (ref_y - y[i]) * ref_cos
        limit = cross_track_limit_m_s
        cross_track_memory[i] = clamp(cross_track_memory[i] + cross * dt_s, -limit, limit)
        trim = cross_track_gain_rad_m_s * cross_track_memory[i]
        steer_rad[i] = (-theta if turn_direction > 0 else theta) - chord_bias + trim
    return steer_rad
