"""One vehicle driven along one trajectory: its world, its rollout, and what it measured.

``simulate_vehicle`` needs no run folder: tests, the benchmark and the stage all call it. It builds
a :class:`World` of one vehicle, settles it and rolls it out (:mod:`world`, :mod:`rollout`).
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Literal

import numpy as np

from stages.simulate.feasibility import FeasibilityIssue, find_infeasible
from stages.simulate.ground import Ground
from stages.simulate.leadin import LeadIn, with_lead_in
from stages.simulate.metrics import TrackingErrors, errors_against
from stages.simulate.presets import VehiclePreset
from stages.simulate.reference import Reference, build_reference, denoised
from stages.simulate.rollout import Drive, rollout
from stages.simulate.servo import PDServo, ServoGains
from stages.simulate.stanley import Stanley, StanleyGains
from stages.simulate.vehicle import BrakeMode
from stages.simulate.world import (
    DEFAULT_CONTROL_RATE_HZ,
    DEFAULT_TIMESTEP_S,
    World,
    WorldVehicle,
    physics_steps_per_control,
)
from stages.trajectory import Trajectory

ControllerName = Literal["pd_servo", "stanley"]
DEFAULT_LOOKAHEAD_S = 0.1


@dataclass(frozen=True)
class SimulationOutput(Drive):
    """The simulated run at the control rate; samples before ``input_start`` are the lead-in."""

    input_start: int
    errors: TrackingErrors
    max_penetration_m: float
    max_lateral_accel_m_s2: float
    infeasible: list[FeasibilityIssue]
    diverged: bool
    """The physics became non-finite; the outputs end where it did."""
    wall_time_s: float
    ground: Ground = field(repr=False)
    mjcf: str = field(repr=False)

    @property
    def simulated_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.wall_time_s


def make_controller(
    name: ControllerName,
    world: World,
    vehicles: Sequence[int],
    lookahead_s: float,
    gains: ServoGains | StanleyGains | None,
) -> PDServo | Stanley:
    """The named controller on ``vehicles`` of ``world``, with its default gains unless ``gains`` are given."""
    if name == "pd_servo":
        return PDServo(world, vehicles, lookahead_s, gains or ServoGains())
    if name == "stanley":
        return Stanley(world, vehicles, lookahead_s, gains or StanleyGains())
    raise ValueError(f"unknown controller '{name}'")


def reference_for(traj: Trajectory, preset: VehiclePreset, lead: LeadIn, dt_s: float) -> Reference:
    """What a vehicle follows: ``traj`` denoised, after its lead-in, resampled every ``dt_s``."""
    return build_reference(with_lead_in(denoised(traj), lead, dt_s), preset.wheelbase_m, dt_s)


def simulate_vehicle(
    traj: Trajectory,
    preset: VehiclePreset,
    controller: ControllerName = "pd_servo",
    *,
    lookahead_s: float = DEFAULT_LOOKAHEAD_S,
    timestep_s: float = DEFAULT_TIMESTEP_S,
    control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
    lead: LeadIn = LeadIn(),
    gains: ServoGains | StanleyGains | None = None,
    name: str = "ego",
    brakes: BrakeMode = "abs",
) -> SimulationOutput:
    """Drive ``preset`` along ``traj`` (after a lead-in) and measure how well it followed."""
    started = time.perf_counter()
    dt_s = physics_steps_per_control(timestep_s, control_rate_hz) * timestep_s
    ref = reference_for(traj, preset, lead, dt_s)
    world = World([WorldVehicle(name, preset, ref)], timestep_s=timestep_s, control_rate_hz=control_rate_hz, brakes=brakes)
    state = world.start_state([min(lead.initial_speed_m_s, float(traj.speed[0]))])
    run = rollout(world, state, [make_controller(controller, world, [0], lookahead_s, gains)], world.end_s)
    drive = run.drives[0]
    input_start = world.step_at(float(traj.t_s[0]))  # after the lead-in's samples
    lateral = np.abs(drive.speed[input_start:] * drive.yaw_rate_rad_s[input_start:])
    return SimulationOutput(
        **{f.name: getattr(drive, f.name) for f in fields(Drive)}, input_start=input_start,
        errors=errors_against(drive, traj), max_penetration_m=float(drive.penetration_m.max(initial=0.0)),
        max_lateral_accel_m_s2=float(lateral.max(initial=0.0)), infeasible=find_infeasible(traj, preset),
        diverged=run.diverged, wall_time_s=time.perf_counter() - started, ground=world.ground, mjcf=world.mjcf,
    )  # fmt: skip
