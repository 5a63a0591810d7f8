"""The ``simulate`` stage: the ego vehicle driven along the fused (or a given) trajectory.

Reads ``fuse/trajectory.csv`` (or the file ``trajectory`` names: CSV t_s, x, y[, z, yaw, speed] in
ENU metres, or GPX), the ego's preset from the run's scene (a sedan without one), and writes
``simulate/scene.xml`` (the MJCF world, open it with MuJoCo's ``simulate`` viewer) and
``simulate/trajectories.csv`` (vehicle, t_s, x, y, z, yaw, speed, steer, torque at the control
rate; rows before the input's first time are the lead-in). The returned result is the stage's
``stats.json``.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, PositiveFloat, PositiveInt

from stages.artifacts import Run, atomic_path
from stages.config import FieldProblem, stage_config
from stages.errors import InputError
from stages.geodesy import EnuFrame
from stages.simulate.leadin import LeadIn, lead_in_duration_s
from stages.simulate.presets import VehiclePreset, vehicle_preset
from stages.simulate.servo import ServoGains
from stages.simulate.stanley import StanleyGains
from stages.simulate.simulation import DEFAULT_LOOKAHEAD_S, SimulationOutput, simulate_vehicle
from stages.simulate.vehicle import BrakeMode
from stages.simulate.world import DEFAULT_CONTROL_RATE_HZ, DEFAULT_TIMESTEP_S
from stages.trajectory import Trajectory, read_trajectory

STAGE = "simulate"


@stage_config
class SimulateConfig:
    """How the ego vehicle is simulated."""

    controller: Literal["pd_servo", "stanley"] = "pd_servo"
    """The PD servo of the paper, or the Stanley baseline."""
    lookahead_s: PositiveFloat = DEFAULT_LOOKAHEAD_S
    """How far ahead the servo's target lies (0.1 s tracked best of 1/30-0.5 s on five drives)."""
    lookahead_frames: PositiveInt | None = None
    """The look-ahead in input samples instead (the paper: three frames); overrides lookahead_s."""
    timestep_s: Annotated[float, Field(gt=0, le=0.05)] = DEFAULT_TIMESTEP_S
    """Physics step; above ~5 ms tyres sink several millimetres into the ground. At most 50 ms,
    which at 20 m/s is already a metre per step."""
    control_rate_hz: PositiveFloat = DEFAULT_CONTROL_RATE_HZ
    """How often the controller acts; at most once per physics step."""
    brakes: BrakeMode = "abs"
    """``abs``: every wheel's brake held to its tyre's grip, so the wheels keep rolling (a stop at
    ~0.95 mu*g); ``locked``: the brakes as commanded, so a hard stop locks the wheels and slides."""
    trajectory: Path | None = None
    """A trajectory file to drive instead of fuse/trajectory.csv (CSV or GPX)."""
    lead_in: LeadIn = field(default_factory=LeadIn)
    """The hypothetical trajectory from rest onto the input's start (paper fig. 4)."""
    servo: ServoGains = field(default_factory=ServoGains)
    """Gains of the PD servo."""
    stanley: StanleyGains = field(default_factory=StanleyGains)
    """Gains of the Stanley baseline."""
    max_duration_s: PositiveFloat = 600.0
    """Longest simulated time (lead-in and input); a longer input is refused before the
    simulation starts (a t_s in milliseconds makes a drive a thousand times too long)."""
    max_samples: PositiveInt = 1_000_000
    """Most samples an input trajectory may have."""

    def __post_init__(self):
        if self.control_rate_hz * self.timestep_s > 1:
            rate = f"{self.control_rate_hz:g} Hz is faster than the physics steps ({1 / self.timestep_s:g} Hz)"
            raise FieldProblem("control_rate_hz", rate)


@dataclass
class SimulateResult:
    """``simulate/stats.json``: how closely the simulated ego followed its input."""

    source: str
    preset: str
    controller: str
    lookahead_s: float
    duration_s: float
    lead_in_s: float
    rms_error_m: float
    """RMS horizontal distance to the input at the same time."""
    max_error_m: float
    max_error_at_t_s: float
    cross_track_rms_m: float
    timing_rms_s: float
    """Along-track error over the input's speed, while it moves >= 1 m/s."""
    timing_max_s: float
    max_penetration_m: float
    max_lateral_accel_m_s2: float
    ground: str
    """"plane", or "height field" where the input's heights span more than 5 cm."""
    infeasible: list[dict]
    """Stretches beyond the car's grip, steering or torque: reason, times, where, demand, limit."""
    diverged: bool
    warnings: list[str]
    """What a reader of the result must know: each infeasible stretch, a diverged simulation."""
    real_time_factor: float
    wall_time_s: float


def _input_trajectory(run: Run, cfg: SimulateConfig) -> tuple[Trajectory, Path]:
    if cfg.trajectory is None:
        path = run.require("fuse", "trajectory.csv")
        return read_trajectory(path), path
    frame = None
    if run.has("ingest", "origin.json"):  # a GPX then lands in the run's own ENU frame
        origin = run.read_json("ingest", "origin.json")
        frame = EnuFrame(origin["lat"], origin["lon"], origin["alt"])
    return read_trajectory(cfg.trajectory, frame), Path(cfg.trajectory)


def check_size(traj: Trajectory, source: Path, cfg: SimulateConfig) -> None:
    """Refuse an input longer than the bounds before the simulation allocates and runs for it."""
    if len(traj) > cfg.max_samples:
        raise InputError(
            source, f"{len(traj)} samples, more than simulate.max_samples = {cfg.max_samples}; raise it to simulate it"
        )
    input_s, lead_s = float(traj.t_s[-1] - traj.t_s[0]), lead_in_duration_s(traj, cfg.lead_in)
    if input_s + lead_s > cfg.max_duration_s:
        raise InputError(
            source,
            f"t_s spans {input_s:g} s (plus a {lead_s:.3g} s lead-in), more than simulate.max_duration_s = "
            f"{cfg.max_duration_s:g} s; is t_s in seconds? Raise max_duration_s to simulate it",
        )


def _ego(run: Run) -> tuple[str, VehiclePreset]:
    if not (run.root / Run.SCENE).exists():
        return "ego", vehicle_preset("sedan")
    spec = run.scene().ego
    return spec.name, vehicle_preset(spec.preset, spec.overrides, run.root / Run.SCENE, "ego")


def lookahead_seconds(cfg: SimulateConfig, traj: Trajectory) -> float:
    if cfg.lookahead_frames is None:
        return cfg.lookahead_s
    return cfg.lookahead_frames * float(np.median(np.diff(traj.t_s)))


def trajectories_table(vehicle: str, out: SimulationOutput) -> dict[str, np.ndarray]:
    return {
        "vehicle": np.full(len(out.t_s), vehicle),
        "t_s": out.t_s, "x": out.x, "y": out.y, "z": out.z, "yaw": out.yaw, "speed": out.speed,
        "steer": out.steer_rad, "torque": out.torque_nm,
    }  # fmt: skip


def result_warnings(out: SimulationOutput) -> list[str]:
    lines = [
        f"{i.reason} beyond the car's limit at {i.t_start_s:.2f}-{i.t_end_s:.2f} s "
        f"(demand {i.demand:.3g} {i.unit}, limit {i.limit:.3g} {i.unit}): the input asks more than the car has"
        for i in out.infeasible
    ]
    return lines + (["the simulation diverged from its input; the result does not follow it"] if out.diverged else [])


def run(run: Run, cfg: SimulateConfig) -> SimulateResult:
    traj, source = _input_trajectory(run, cfg)
    check_size(traj, source, cfg)
    vehicle, preset = _ego(run)
    lookahead_s = lookahead_seconds(cfg, traj)
    out = simulate_vehicle(
        traj, preset, cfg.controller, lookahead_s=lookahead_s, timestep_s=cfg.timestep_s,
        control_rate_hz=cfg.control_rate_hz, lead=cfg.lead_in,
        gains=cfg.servo if cfg.controller == "pd_servo" else cfg.stanley, brakes=cfg.brakes,
    )  # fmt: skip
    with atomic_path(run.path(STAGE, "scene.xml")) as tmp:
        tmp.write_text(out.mjcf)
    run.write_table(STAGE, "trajectories.csv", trajectories_table(vehicle, out))
    e = out.errors
    return SimulateResult(
        source=str(source), preset=preset.name, controller=cfg.controller, lookahead_s=lookahead_s,
        duration_s=float(traj.t_s[-1] - traj.t_s[0]), lead_in_s=float(out.t_s[out.input_start] - out.t_s[0]),
        rms_error_m=e.rms_m, max_error_m=e.max_m, max_error_at_t_s=e.max_at_t_s, cross_track_rms_m=e.cross_track_rms_m,
        timing_rms_s=e.timing_rms_s, timing_max_s=e.timing_max_s, max_penetration_m=out.max_penetration_m,
        max_lateral_accel_m_s2=out.max_lateral_accel_m_s2, ground="plane" if out.ground.is_flat else "height field",
        infeasible=[asdict(i) for i in out.infeasible], diverged=out.diverged, warnings=result_warnings(out),
        real_time_factor=out.real_time_factor, wall_time_s=out.wall_time_s,
    )  # fmt: skip
