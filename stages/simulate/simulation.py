"""One vehicle driven along one trajectory: the control loop and what it measured.

``simulate_vehicle`` needs no run folder: tests, the benchmark and the stage all call it.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Literal

import mujoco
import numpy as np

from stages.simulate.feasibility import FeasibilityIssue, find_infeasible
from stages.simulate.ground import Ground, deepest_penetration_m, ground_along_path
from stages.simulate.leadin import LeadIn, with_lead_in
from stages.simulate.metrics import TrackingErrors, tracking_errors
from stages.simulate.presets import VehiclePreset
from stages.simulate.reference import Reference, build_reference, denoised
from stages.simulate.servo import PDServo, ServoGains
from stages.simulate.stanley import Stanley, StanleyGains
from stages.simulate.vehicle import Vehicle, compile_world, ground_geom_id, world_mjcf
from stages.trajectory import Trajectory

Controller = Literal["pd_servo", "stanley"]
DEFAULT_LOOKAHEAD_S = 0.1
DEFAULT_TIMESTEP_S = 0.002
DEFAULT_CONTROL_RATE_HZ = 100.0
SETTLE_S = 0.3
"""Suspension settling before the clock starts, with the brakes on, so spawning leaves no bounce."""


@dataclass
class SimulationOutput:
    """The simulated run at the control rate; samples before ``input_start`` are the lead-in."""

    t_s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray
    steer_rad: np.ndarray
    """Commanded bicycle steering angle."""
    torque_nm: np.ndarray
    """Commanded drive (> 0) or brake (< 0) torque, summed over the two front wheels."""
    penetration_m: np.ndarray
    """Deepest tyre penetration into the ground after each control step (sampled at the control rate)."""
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
    name: Controller, ref: Reference, preset: VehiclePreset, lookahead_s: float, gains: ServoGains | StanleyGains | None
):
    """The named controller on ``ref``, with its default gains unless ``gains`` are given."""
    if name == "pd_servo":
        return PDServo(ref, preset, lookahead_s, gains or ServoGains())
    if name == "stanley":
        return Stanley(ref, preset, lookahead_s, gains or StanleyGains())
    raise ValueError(f"unknown controller '{name}'")


def _settle(model: mujoco.MjModel, data: mujoco.MjData, vehicle: Vehicle, ref: Reference, speed_m_s: float) -> None:
    vehicle.spawn(data, ref.x[0], ref.y[0], ref.z[0], ref.yaw[0], 0.0)
    vehicle.apply(data, 0.0, 0.0, hold=True)
    mujoco.mj_step(model, data, nstep=max(1, round(SETTLE_S / model.opt.timestep)))
    a, v = vehicle.qpos_adr, vehicle.dof_adr
    data.qpos[a : a + 2] = ref.x[0], ref.y[0]
    data.qvel[v : v + 6] = 0.0
    if speed_m_s > 0:
        vehicle.spawn(data, ref.x[0], ref.y[0], float(data.qpos[a + 2]), ref.yaw[0], speed_m_s)
    data.time = 0.0


def simulate_vehicle(
    traj: Trajectory,
    preset: VehiclePreset,
    controller: Controller = "pd_servo",
    *,
    lookahead_s: float = DEFAULT_LOOKAHEAD_S,
    timestep_s: float = DEFAULT_TIMESTEP_S,
    control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
    lead: LeadIn = LeadIn(),
    gains: ServoGains | StanleyGains | None = None,
    name: str = "ego/",
) -> SimulationOutput:
    """Drive ``preset`` along ``traj`` (after a lead-in) and measure how well it followed."""
    started = time.perf_counter()
    nstep = max(1, round(1.0 / (control_rate_hz * timestep_s)))
    dt_s = nstep * timestep_s
    full = with_lead_in(denoised(traj), lead, dt_s)
    input_start = len(full) - len(traj)
    ref = build_reference(full, preset.wheelbase_m, dt_s)
    ground = ground_along_path(ref.x, ref.y, ref.z)
    xml = world_mjcf([(name, preset, (ref.x[0], ref.y[0], ref.z[0]), float(ref.yaw[0]))], ground, timestep_s)
    model, data = compile_world(xml)
    vehicle = Vehicle(model, name, preset)
    _settle(model, data, vehicle, ref, min(lead.initial_speed_m_s, float(traj.speed[0])))
    ctl = make_controller(controller, ref, preset, lookahead_s, gains)
    ground_id = ground_geom_id(model)
    n = ref.n_input
    log = np.full((n, 9), np.nan)
    diverged = False
    for k in range(n):
        s = vehicle.state(data)
        if not (math.isfinite(s.x) and math.isfinite(s.speed)):
            diverged, n = True, k
            break
        cmd = ctl.command(k, s)
        vehicle.apply(data, *cmd)
        mujoco.mj_step(model, data, nstep=nstep)
        log[k] = (
            s.x, s.y, s.z, s.yaw, s.speed, s.yaw_rate, cmd.steer_rad, 2 * cmd.wheel_torque_nm,
            deepest_penetration_m(model, data, ground_id),
        )  # fmt: skip
    log = log[:n]
    on_input = slice(input_start, n)
    t_sim = ref.t_s[:n]
    timed = traj.t_s <= t_sim[-1]  # the input's own samples are the yardstick, not the resampling
    errors = tracking_errors(
        traj.t_s[timed], np.interp(traj.t_s[timed], t_sim, log[:, 0]), np.interp(traj.t_s[timed], t_sim, log[:, 1]),
        traj.x[timed], traj.y[timed], traj.yaw[timed], traj.speed[timed],
    )  # fmt: skip
    lateral = np.abs(log[on_input, 4] * log[on_input, 5])
    return SimulationOutput(
        t_s=t_sim, x=log[:, 0], y=log[:, 1], z=log[:, 2], yaw=np.unwrap(log[:, 3]), speed=log[:, 4],
        steer_rad=log[:, 6], torque_nm=log[:, 7], input_start=input_start, errors=errors,
        penetration_m=log[:, 8], max_penetration_m=float(log[:, 8].max(initial=0.0)),
        max_lateral_accel_m_s2=float(lateral.max(initial=0.0)),
        infeasible=find_infeasible(traj, preset), diverged=diverged,
        wall_time_s=time.perf_counter() - started, ground=ground, mjcf=xml,
    )  # fmt: skip
