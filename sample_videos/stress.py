"""The stress set: drives generated in code (no video) that ask the car for its limits.

These are the inputs the trajectory optimiser is judged on: the PD servo alone falls short on
them. Each case is a trajectory of the reference point (rear-axle centre) from the origin heading
east at z = 0, sampled at 30 Hz with analytic yaw and speed, a vehicle preset and the road's
friction:

- the ISO 3888-1 double lane change (ISO 3888-1:2018, "Passenger cars - Test track for a severe
  lane-change manoeuvre - Part 1: Double lane-change") at 60, 80 and 100 km/h on dry (mu 0.9)
  and wet (mu 0.5) asphalt in the sedan, and at 80 km/h dry in the van;
- a 15 m radius hairpin (a 180 degree turn) at 40 km/h between straights: v^2/R = 8.2 m/s^2;
- an emergency stop from 100 km/h at 0.9 g (mu g on dry asphalt) to standstill.

The road's friction reaches the simulated car as its preset's ``tyre_friction`` (a scene
override, :func:`stages.simulate.presets.vehicle_preset`): the MJCF gives it to every tyre geom
and the ground plane takes the largest tyre friction of the scene (``vehicle.world_mjcf``), and
MuJoCo's contact uses the larger of its two geoms' frictions, so a tyre on the road grips at
exactly ``road_friction``; the ABS limit and the feasibility limits read the same field. The
sedan's own preset (mu 1.0) is overridden to 0.9 on the dry cases, as the brief's dry asphalt.

The lane change's centreline makes each lateral offset within its offset section (the section
lengths along x, east), so its peak curvature is the quintic's 5.77 x 3.5 m / (25 m)^2 = 0.032 1/m
(0.0316 along the arc) in the offset back: 8.8 m/s^2 lateral at 60 km/h, 15.6 at 80 and 24.2 at
100. Every lane change therefore asks more than the usable grip (0.8 mu g, :mod:`feasibility`),
the 60 km/h dry one mu g itself; a driver on the real cone course uses the lanes' widths (the
sedan has 0.2-0.3 m each side) and starts each offset earlier, which this centreline does not.

    python sample_videos/stress.py [--controller pd_servo stanley] [--case NAME ...]

prints the measured table (deviations, infeasible limits, wall time) for each controller.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from stages.simulate.feasibility import FeasibilityIssue, find_infeasible  # noqa: E402
from stages.simulate.metrics import TrackingErrors, errors_against  # noqa: E402
from stages.simulate.presets import VehiclePreset, vehicle_preset  # noqa: E402
from stages.simulate.simulation import SimulationOutput, simulate_vehicle  # noqa: E402
from stages.simulate.synthetic import drive, smooth_step  # noqa: E402
from stages.simulate.vehicle import GRAVITY_M_S2  # noqa: E402
from stages.trajectory import Trajectory  # noqa: E402

RATE_HZ = 30.0
OVERSAMPLE = 20
"""Time-profile drives are integrated at 20 x 30 Hz and kept at 30 Hz (position error ~ dt^2)."""
KMH = 1 / 3.6
DRY_MU = 0.9
WET_MU = 0.5

# ISO 3888-1 double lane change, section lengths along the track (m) and the lateral offset.
ENTRY_M = 15.0
"""Section 1: the entry lane, width 1.1 w + 0.25 m."""
OFFSET_M = 30.0
"""Section 2: the offset from the entry lane to the side lane."""
SIDE_LANE_M = 25.0
"""Section 3: the side lane, width 1.2 w + 0.25 m."""
OFFSET_BACK_M = 25.0
"""Section 4: the offset back."""
EXIT_M = 15.0
"""Section 5: the exit lane, width 1.3 w + 0.25 m."""
RUN_OUT_M = 15.0
"""Straight run-out after the exit lane (not part of the cone course)."""
LATERAL_OFFSET_M = 3.5
"""The side lane's offset (to the left, as ISO 3888-1); the centreline needs only this."""
SIDE_LANE_START_M = ENTRY_M + OFFSET_M
EXIT_START_M = SIDE_LANE_START_M + SIDE_LANE_M + OFFSET_BACK_M
COURSE_M = EXIT_START_M + EXIT_M + RUN_OUT_M

HAIRPIN_RADIUS_M = 15.0
HAIRPIN_SPEED_M_S = 40 * KMH
HAIRPIN_RAMP_S = 0.6
"""Curvature eased in and out over 0.6 s (6.7 m), so the path's curvature is continuous: the
sedan's bicycle steering (wheelbase / radius, 0.19 rad) then turns at up to 0.49 rad/s, inside its
0.8 rad/s."""
STRAIGHT_S = 2.0

STOP_SPEED_M_S = 100 * KMH
STOP_DECEL_M_S2 = 0.9 * GRAVITY_M_S2
STOP_RAMP_S = 0.3
"""Deceleration from 0 to its peak (and back to 0 at standstill) by a cosine ramp over 0.3 s:
a hard brake application builds in 0.2-0.4 s (Gillespie 1992, ch. 3; Burckhardt, Braking of road
vehicles, 1993)."""
STOP_CRUISE_S = 1.0
STOP_HOLD_S = 2.0


@dataclass(frozen=True)
class StressCase:
    name: str
    trajectory: Trajectory
    preset: str
    road_friction: float
    """Tyre-road friction coefficient; the preset's ``tyre_friction`` is overridden with it."""
    note: str


def smootherstep(u: np.ndarray) -> np.ndarray:
    """Quintic smoothstep 10u^3 - 15u^4 + 6u^5 on [0, 1], held outside: its first and second
    derivatives vanish at both ends (minimum-jerk transition, Flash & Hogan 1985)."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def _smootherstep_d1(u: np.ndarray) -> np.ndarray:
    inside = (u > 0) & (u < 1)
    return np.where(inside, 30 * u**2 * (1 - u) ** 2, 0.0)


def _smootherstep_d2(u: np.ndarray) -> np.ndarray:
    inside = (u > 0) & (u < 1)
    return np.where(inside, 60 * u * (1 - u) * (1 - 2 * u), 0.0)


def _offset_sections() -> tuple[tuple[float, float, float], ...]:
    """(start x, length, sign) of each offset section of the course."""
    return (ENTRY_M, OFFSET_M, 1.0), (SIDE_LANE_START_M + SIDE_LANE_M, OFFSET_BACK_M, -1.0)


def lane_change_centreline(x_m: np.ndarray, offset_m: float = LATERAL_OFFSET_M) -> tuple[np.ndarray, ...]:
    """The double lane change's centreline y(x) and its first two derivatives dy/dx, d2y/dx2.

    Straight in the entry, side and exit lanes; a quintic smoothstep across each offset section
    (C2: curvature continuous and zero where each lane begins), so the path is in the side lane,
    ``offset_m`` to the left, from the side lane's start to its end and back on the axis from the
    exit lane's start.
    """
    y, dy, d2y = (np.zeros_like(x_m, dtype=float) for _ in range(3))
    for start_m, length_m, sign in _offset_sections():
        u = (x_m - start_m) / length_m
        y += sign * offset_m * smootherstep(u)
        dy += sign * offset_m * _smootherstep_d1(u) / length_m
        d2y += sign * offset_m * _smootherstep_d2(u) / length_m**2
    return y, dy, d2y


def _clock(duration_s: float, rate_hz: float = RATE_HZ) -> np.ndarray:
    return np.arange(0.0, duration_s + 1e-9, 1 / rate_hz)


def lane_change(speed_m_s: float, offset_m: float = LATERAL_OFFSET_M) -> Trajectory:
    """The ISO 3888-1 course's centreline driven at constant ``speed_m_s``, sampled at 30 Hz.

    x(s) is the inverse of the centreline's arc length, tabulated every millimetre; y, yaw
    (atan dy/dx) and speed are analytic at each sample.
    """
    x_fine = np.linspace(0.0, COURSE_M, int(COURSE_M * 1000) + 1)
    ds = np.hypot(1.0, lane_change_centreline(x_fine, offset_m)[1])
    s_fine = np.concatenate([[0.0], np.cumsum((ds[1:] + ds[:-1]) / 2 * np.diff(x_fine))])
    t = _clock(s_fine[-1] / speed_m_s)
    x = np.interp(speed_m_s * t, s_fine, x_fine)
    y, dy, _ = lane_change_centreline(x, offset_m)
    return Trajectory(t, x, y, np.zeros_like(t), np.arctan(dy), np.full_like(t, speed_m_s))


def _profiled(duration_s: float, speed_of_t, curvature_of_t) -> Trajectory:
    """A drive integrated from speed and curvature profiles (functions of time) on an
    oversampled clock, kept at 30 Hz: speed exact, yaw and position to ~1e-6 of their scale."""
    t_fine = _clock(duration_s, RATE_HZ * OVERSAMPLE)
    fine = drive(t_fine, speed_of_t(t_fine), curvature_of_t(t_fine))
    return fine.take(np.arange(0, len(t_fine), OVERSAMPLE))


def hairpin_times_s(radius_m: float = HAIRPIN_RADIUS_M, speed_m_s: float = HAIRPIN_SPEED_M_S) -> tuple[float, ...]:
    """Start of the curvature ramp in, of the constant arc, of the ramp out, of the straight out.

    Each cosine ramp turns as much as half its length of arc, so the arc lasts pi R / v minus one
    ramp for the whole turn to be 180 degrees.
    """
    arc_s = np.pi * radius_m / speed_m_s - HAIRPIN_RAMP_S
    t0 = STRAIGHT_S
    return t0, t0 + HAIRPIN_RAMP_S, t0 + HAIRPIN_RAMP_S + arc_s, t0 + 2 * HAIRPIN_RAMP_S + arc_s


def hairpin(radius_m: float = HAIRPIN_RADIUS_M, speed_m_s: float = HAIRPIN_SPEED_M_S) -> Trajectory:
    """A straight, a left half turn on a ``radius_m`` arc with eased curvature, and a straight back."""
    t_in, t_arc, t_out, t_back = hairpin_times_s(radius_m, speed_m_s)

    def curvature(t):
        return (smooth_step(t, t_in, t_arc) - smooth_step(t, t_out, t_back)) / radius_m

    return _profiled(t_back + STRAIGHT_S, lambda t: np.full_like(t, speed_m_s), curvature)


def stop_times_s(speed_m_s: float = STOP_SPEED_M_S, decel_m_s2: float = STOP_DECEL_M_S2) -> tuple[float, float]:
    """When braking starts and when the car stands (the ramps in and out each cost half their time)."""
    return STOP_CRUISE_S, STOP_CRUISE_S + speed_m_s / decel_m_s2 + STOP_RAMP_S


def _ramp_integral_s(t_s: np.ndarray, t0_s: float, t1_s: float) -> np.ndarray:
    """Integral over time of :func:`smooth_step` (0 before t0; half the ramp at t1; then + t - t1)."""
    span = t1_s - t0_s
    u = np.clip((t_s - t0_s) / span, 0.0, 1.0)
    return span * (u - np.sin(np.pi * u) / np.pi) / 2 + np.maximum(t_s - t1_s, 0.0)


def emergency_stop(speed_m_s: float = STOP_SPEED_M_S, decel_m_s2: float = STOP_DECEL_M_S2) -> Trajectory:
    """Cruise 1 s, brake at ``decel_m_s2`` (cosine ramps in and out) to standstill, stand 2 s."""
    t_brake, t_stand = stop_times_s(speed_m_s, decel_m_s2)
    t_release = t_stand - STOP_RAMP_S

    def speed(t):
        lost = _ramp_integral_s(t, t_brake, t_brake + STOP_RAMP_S) - _ramp_integral_s(t, t_release, t_stand)
        return np.maximum(speed_m_s - decel_m_s2 * lost, 0.0)

    hold_end_s = np.ceil((t_stand + STOP_HOLD_S) * RATE_HZ - 1e-9) / RATE_HZ  # a whole 2 s on the clock
    return _profiled(hold_end_s, speed, np.zeros_like)


def peak_lateral_m_s2(traj: Trajectory) -> float:
    """Largest speed x yaw rate of a trajectory (m/s^2)."""
    return float(np.abs(traj.speed * np.gradient(traj.yaw, traj.t_s)).max())


def _lane_change_case(speed_kmh: float, road: str, mu: float, preset: str = "sedan") -> StressCase:
    traj = lane_change(speed_kmh * KMH)
    note = (
        f"ISO 3888-1 double lane change at {speed_kmh:g} km/h, {road} (mu {mu:g}), {preset}: peak lateral "
        f"demand {peak_lateral_m_s2(traj):.1f} m/s^2 (offset back) against mu g {mu * GRAVITY_M_S2:.1f}"
    )
    suffix = "" if preset == "sedan" else f"_{preset}"
    return StressCase(f"lane_change_{speed_kmh:g}kmh_{road}{suffix}", traj, preset, mu, note)


def stress_cases() -> list[StressCase]:
    """Every case of the stress set, lane changes first."""
    roads = (("dry", DRY_MU), ("wet", WET_MU))
    lane_changes = [_lane_change_case(v, road, mu) for road, mu in roads for v in (60, 80, 100)]
    hairpin_m_s2 = HAIRPIN_SPEED_M_S**2 / HAIRPIN_RADIUS_M
    hairpin_note = (
        f"{HAIRPIN_RADIUS_M:g} m radius 180 deg hairpin at 40 km/h, dry: v^2/R = "
        f"{hairpin_m_s2:.2f} m/s^2 = {hairpin_m_s2 / GRAVITY_M_S2:.2f} g"
    )
    stop_g = STOP_DECEL_M_S2 / GRAVITY_M_S2
    stop_note = f"emergency stop from 100 km/h at {stop_g:.1f} g (ramp {STOP_RAMP_S:g} s), dry: mu g braking"
    return [
        *lane_changes,
        _lane_change_case(80, "dry", DRY_MU, "van"),
        StressCase("hairpin_15m_40kmh", hairpin(), "sedan", DRY_MU, hairpin_note),
        StressCase("emergency_stop_100kmh", emergency_stop(), "sedan", DRY_MU, stop_note),
    ]


def case_preset(case: StressCase) -> VehiclePreset:
    """The case's preset with its tyre friction set to the road's."""
    return vehicle_preset(case.preset, {"tyre_friction": case.road_friction}, where=case.name)


@dataclass(frozen=True)
class CaseRun:
    """One case simulated: the output, its errors against the input and the input's infeasible stretches."""

    case: StressCase
    output: SimulationOutput
    errors: TrackingErrors
    """Horizontal deviation from the input at the input's own times (max_m, rms_m, ...)."""
    infeasible: list[FeasibilityIssue]
    max_heading_error_rad: float
    """Largest heading difference from the input at its times: past pi/2 the car spun out."""

    @property
    def limits(self) -> list[str]:
        """The limits the input exceeds (lateral_grip, steering, traction, braking), each once."""
        return sorted({issue.reason for issue in self.infeasible})

    @property
    def spun_out(self) -> bool:
        return self.max_heading_error_rad > np.pi / 2


def heading_error_rad(simulated: Trajectory, traj: Trajectory) -> np.ndarray:
    """The simulated heading minus the input's at the input's times (wrapped to +-pi), up to the run's end."""
    timed = traj.t_s <= simulated.t_s[-1]
    yaw = np.interp(traj.t_s[timed], simulated.t_s, simulated.yaw)
    return np.angle(np.exp(1j * (yaw - traj.yaw[timed])))


def run_case(case: StressCase, **simulate_kwargs) -> CaseRun:
    """Simulate ``case`` with :func:`simulate_vehicle` (``simulate_kwargs`` such as ``controller``,
    ``lookahead_s``, ``gains``, ``lead``) and measure it."""
    preset = case_preset(case)
    out = simulate_vehicle(case.trajectory, preset, **simulate_kwargs)
    heading = float(np.abs(heading_error_rad(out, case.trajectory)).max(initial=0.0))
    return CaseRun(case, out, errors_against(out, case.trajectory), find_infeasible(case.trajectory, preset), heading)


HEADER = (
    "| case | controller | max dev (m) | RMS dev (m) | cross-track RMS (m) | timing max (s) | max heading err (deg) "
    "| peak lateral sim/input (m/s^2) | infeasible | wall (s) |"
)


def table_row(r: CaseRun, controller: str) -> str:
    """One markdown row of :data:`HEADER` for a run."""
    state = " spun out" if r.spun_out else (" diverged" if r.output.diverged else "")
    e = r.errors
    return (
        f"| {r.case.name} | {controller} | {e.max_m:.3f} | {e.rms_m:.3f} | {e.cross_track_rms_m:.3f} | "
        f"{e.timing_max_s:.2f} | {np.degrees(r.max_heading_error_rad):.1f}{state} | "
        f"{r.output.max_lateral_accel_m_s2:.1f} / {peak_lateral_m_s2(r.case.trajectory):.1f} | {', '.join(r.limits) or '-'} | {r.output.wall_time_s:.1f} |"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", nargs="+", default=["pd_servo", "stanley"], choices=["pd_servo", "stanley"])
    parser.add_argument("--case", nargs="*", help="case names (default: all)")
    args = parser.parse_args(argv)
    cases = [c for c in stress_cases() if not args.case or c.name in args.case]
    print(HEADER, "|---" * HEADER.count("|", 1) + "|", sep="\n")
    for controller in args.controller:
        for case in cases:
            print(table_row(run_case(case, controller=controller), controller), flush=True)


if __name__ == "__main__":
    main()
