"""The baseline: a Stanley lateral controller with a PID speed loop, on the same car.

Stanley (Hoffmann et al., 2007) steers the front axle by its heading error to the path plus
``atan(k * e / (v + v_soft))`` of its cross-track error ``e``. Its path here is the front-axle path
of :mod:`reference` at the time-synchronised point (on a path followed in time the nearest point
and the synchronised one differ only by the along-track error). The path's own heading at the
front axle includes the curvature, so the heading term is the curvature feed-forward.

The speed loop is a PID on the speed error: proportional on it, integral through the along-track
error (the exact integral of the speed error, without drift), and derivative through the
reference's acceleration, fed forward with rolling resistance and slope as for the PD servo.
Like the servo it drives any number of a world's vehicles at once, on arrays with one entry a vehicle.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from pydantic import NonNegativeFloat, PositiveFloat

from stages.config import stage_config
from stages.simulate.actuation import Commands, GroupController, along_track_error_m, feedforward_force_n
from stages.simulate.fleet import VehicleStates
from stages.simulate.world import World, WorldVehicle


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


class Stanley(GroupController):
    """Stanley steering and a PID speed loop on the ``vehicles`` (indices) of ``world``.

    The look-ahead only decides how long a stop must last to be held by the brakes.
    """

    def __init__(self, world: World, vehicles: Sequence[int], lookahead_s: float, gains: StanleyGains = StanleyGains()):
        self.g = gains
        super().__init__(world, vehicles, lookahead_s)

    def per_sample(self, vehicle: WorldVehicle) -> np.ndarray:
        ref = vehicle.reference
        return np.stack([
            ref.x, ref.y, ref.speed, np.cos(ref.yaw), np.sin(ref.yaw), ref.front_x, ref.front_y, ref.front_heading,
            np.cos(ref.front_heading), np.sin(ref.front_heading), feedforward_force_n(ref, vehicle.preset),
        ])  # fmt: skip

    def steer_rad(self, k: int, s: VehicleStates) -> np.ndarray:
        _, _, _, _, _, front_x, front_y, heading, heading_cos, heading_sin, _ = self.table[k]
        c, sn = np.cos(s.yaw), np.sin(s.yaw)
        ex = s.x + self.wheelbase_m * c - front_x
        ey = s.y + self.wheelbase_m * sn - front_y
        cross_track = -ex * heading_sin + ey * heading_cos  # > 0: car left of path
        heading_error = (heading - s.yaw + math.pi) % (2 * math.pi) - math.pi
        g = self.g
        return heading_error - np.arctan2(g.cross_track_gain * cross_track, np.abs(s.speed) + g.soft_speed_m_s)

    def drive_force_n(self, k: int, s: VehicleStates) -> np.ndarray:
        g = self.g
        ref_x, ref_y, ref_v, ref_cos, ref_sin, *_, feedforward = self.table[k]
        along = along_track_error_m(ref_x, ref_y, ref_cos, ref_sin, s.x, s.y)
        feedback = g.speed_gain_1_s * (ref_v - s.speed) + g.integral_gain_1_s2 * along
        return feedforward + self.mass_kg * feedback

    def command(self, k: int, s: VehicleStates, memory: np.ndarray) -> Commands:
        """Commands at control step ``k``; ``memory`` (MEMORY_SLOTS rows, one column a vehicle) is updated."""
        return self.actuation.command(self.steer_rad(k, s), self.drive_force_n(k, s), self.hold[k], s.speed, memory, self.governor_share[k])
