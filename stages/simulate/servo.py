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

The gains are per unit mass, so one set serves every preset.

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

import math

import numpy as np
from pydantic import NonNegativeFloat, PositiveFloat

from stages.config import stage_config
from stages.geometry import wrap_angle
from stages.simulate.actuation import (
    Actuation,
    Command,
    along_track_error_m,
    feedforward_force_n,
    standstill,
)
from stages.simulate.presets import VehiclePreset
from stages.simulate.reference import Reference
from stages.simulate.vehicle import VehicleState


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


class PDServo:
    """The PD servo on one reference; :meth:`command` is called once per control step."""

    def __init__(self, ref: Reference, p: VehiclePreset, lookahead_s: float, gains: ServoGains = ServoGains()):
        self.g = gains
        self.p = p
        self.mass_kg = p.mass_kg
        self.lookahead_s = lookahead_s
        self.dt_s = ref.dt_s
        ahead = ref.index_after(lookahead_s)
        target_s = np.maximum(ref.front_s[ahead], ref.front_s + gains.min_lookahead_m)
        front_tx, front_ty = ref.front_point_at(target_s)
        chord = np.arctan2(front_ty - ref.front_y, front_tx - ref.front_x)
        # Per-step arrays as Python lists: indexing them is several times cheaper than numpy.
        self.ref_x, self.ref_y, self.ref_v = ref.x.tolist(), ref.y.tolist(), ref.speed.tolist()
        self.ref_cos, self.ref_sin = np.cos(ref.yaw).tolist(), np.sin(ref.yaw).tolist()
        self.target_x, self.target_y = ref.x[ahead].tolist(), ref.y[ahead].tolist()
        self.front_tx, self.front_ty = front_tx.tolist(), front_ty.tolist()
        self.chord_bias = wrap_angle(chord - ref.front_heading).tolist()
        self.accel_travel_m = (ref.accel * lookahead_s**2 / 2).tolist()
        self.feedforward = feedforward_force_n(ref, p).tolist()
        self.hold = standstill(ref, lookahead_s).tolist()
        self.actuation = Actuation(p, ref.dt_s)
        self.timing_integral_m_s = 0.0
        self.cross_track_integral_m_s = 0.0

    def drive_force_n(self, k: int, s: VehicleState) -> float:
        """Eq. 1 with damping, feed-forward and the timing integral (see the module docstring)."""
        g = self.g
        c, sn = self.ref_cos[k], self.ref_sin[k]
        to_target = (self.target_x[k] - s.x) * c + (self.target_y[k] - s.y) * sn
        e_look = to_target - s.speed * self.lookahead_s - self.accel_travel_m[k]
        e_now = along_track_error_m(self.ref_x[k], self.ref_y[k], c, sn, s)
        limit = g.timing_limit_m_s
        self.timing_integral_m_s = min(max(self.timing_integral_m_s + e_now * self.dt_s, -limit), limit)
        feedback = (
            g.position_gain_1_s2 * e_look
            + g.damping_gain_1_s * (self.ref_v[k] - s.speed)
            + g.timing_gain_1_s3 * self.timing_integral_m_s
        )
        return self.feedforward[k] + self.mass_kg * feedback

    def steer_rad(self, k: int, s: VehicleState) -> float:
        """Eq. 2 towards the front-axle target, less the reference's own chord angle, plus the trim."""
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        ux = self.front_tx[k] - (s.x + self.p.wheelbase_m * c)
        uy = self.front_ty[k] - (s.y + self.p.wheelbase_m * sn)
        turn_direction = ux * sn - uy * c  # D = d_up . (u x d_fw): > 0 turns right
        norm = math.hypot(ux, uy)
        theta = math.acos(min(max((ux * c + uy * sn) / norm, -1.0), 1.0)) if norm > 0 else 0.0
        # cross-track error of the reference point, > 0 when the input lies left of the car
        cross = -(self.ref_x[k] - s.x) * self.ref_sin[k] + (self.ref_y[k] - s.y) * self.ref_cos[k]
        limit = self.g.cross_track_limit_m_s
        self.cross_track_integral_m_s = min(max(self.cross_track_integral_m_s + cross * self.dt_s, -limit), limit)
        trim = self.g.cross_track_gain_rad_m_s * self.cross_track_integral_m_s
        return (-theta if turn_direction > 0 else theta) - self.chord_bias[k] + trim

    def command(self, k: int, s: VehicleState) -> Command:
        hold = self.hold[k]
        if hold:
            self.timing_integral_m_s = 0.0
        return self.actuation.command(self.steer_rad(k, s), self.drive_force_n(k, s), hold, s.speed)
