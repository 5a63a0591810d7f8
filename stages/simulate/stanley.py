"""The baseline: a Stanley lateral controller with a PID speed loop, on the same car.

Stanley (Hoffmann et al., 2007) steers the front axle by its heading error to the path plus
``atan(k * e / (v + v_soft))`` of its cross-track error ``e``. Its path here is the front-axle path
of :mod:`reference` at the time-synchronised point (on a path followed in time the nearest point
and the synchronised one differ only by the along-track error). The path's own heading at the
front axle includes the curvature, so the heading term is the curvature feed-forward.

The speed loop is a PID on the speed error: proportional on it, integral through the along-track
error (the exact integral of the speed error, without drift), and derivative through the
reference's acceleration, fed forward with rolling resistance and slope as for the PD servo.
"""
from __future__ import annotations

import math

import numpy as np
from pydantic import NonNegativeFloat, PositiveFloat

from stages.config import stage_config
from stages.simulate.actuation import Actuation, Command, along_track_error_m, feedforward_force_n, standstill
from stages.simulate.presets import VehiclePreset
from stages.simulate.reference import Reference
from stages.simulate.vehicle import VehicleState


@stage_config
class StanleyGains:
    """Gains of the Stanley baseline (speed-loop gains per unit mass)."""

    cross_track_gain: PositiveFloat = 8.0
    """k: 1/s, how fast the front axle closes its cross-track error."""
    soft_speed_m_s: PositiveFloat = 1.0
    """Keeps the cross-track term finite at a standstill."""
    speed_gain_1_s: PositiveFloat = 10.0
    """Force per kg per m/s of speed error."""
    integral_gain_1_s2: NonNegativeFloat = 25.0
    """Force per kg per metre of along-track error (the speed error's integral)."""


class Stanley:
    """Stanley steering and a PID speed loop on one reference."""

    def __init__(self, ref: Reference, p: VehiclePreset, lookahead_s: float, gains: StanleyGains = StanleyGains()):
        self.g = gains
        self.p = p
        self.ref_x, self.ref_y, self.ref_v = ref.x.tolist(), ref.y.tolist(), ref.speed.tolist()
        self.ref_cos, self.ref_sin = np.cos(ref.yaw).tolist(), np.sin(ref.yaw).tolist()
        self.front_x, self.front_y = ref.front_x.tolist(), ref.front_y.tolist()
        self.front_heading = ref.front_heading.tolist()
        self.feedforward = feedforward_force_n(ref, p).tolist()
        # the look-ahead only decides how long a stop must last to be held by the brakes
        self.hold = standstill(ref, lookahead_s).tolist()
        self.actuation = Actuation(p, ref.dt_s)

    def steer_rad(self, k: int, s: VehicleState) -> float:
        c, sn = math.cos(s.yaw), math.sin(s.yaw)
        heading = self.front_heading[k]
        ex = s.x + self.p.wheelbase_m * c - self.front_x[k]
        ey = s.y + self.p.wheelbase_m * sn - self.front_y[k]
        cross_track = -ex * math.sin(heading) + ey * math.cos(heading)  # > 0: car left of path
        heading_error = (heading - s.yaw + math.pi) % (2 * math.pi) - math.pi
        return heading_error - math.atan2(self.g.cross_track_gain * cross_track, abs(s.speed) + self.g.soft_speed_m_s)

    def drive_force_n(self, k: int, s: VehicleState) -> float:
        g = self.g
        along = along_track_error_m(self.ref_x[k], self.ref_y[k], self.ref_cos[k], self.ref_sin[k], s)
        feedback = g.speed_gain_1_s * (self.ref_v[k] - s.speed) + g.integral_gain_1_s2 * along
        return self.feedforward[k] + self.p.mass_kg * feedback

    def command(self, k: int, s: VehicleState) -> Command:
        return self.actuation.command(self.steer_rad(k, s), self.drive_force_n(k, s), self.hold[k], s.speed)
