"""A world of vehicles and obstacles compiled once, its clock, and its saved states.

A :class:`World` is built from its vehicles (each a name, a preset and the :class:`Reference` it
is to follow) and the scene's static obstacles. Its MJCF is written and compiled once; the handles
of each vehicle's joints and actuators are gathered into arrays (:class:`Fleet`). Everything that
changes while it runs lives in ``mjData``: the physics and, in ``mjData.userdata``, the
controllers' memory (MEMORY_SLOTS rows, one entry a vehicle: the rate-limited steering angle,
the PD servo's two integrators, and whether the vehicle has been released at a contact) and then
the bumper parts' sets (:mod:`bumpers`). So :meth:`World.save_state` (``mj_getState`` with
``mjSTATE_INTEGRATION``) holds all a rollout needs to continue, and a rollout from a saved state
reproduces the run it was saved from.

The clock counts control steps of ``dt_s`` (a whole number of physics steps) from the earliest
reference's first sample, and every reference must lie on that grid: inputs that start at the
same time, or a whole number of control steps apart, do (their lead-ins are whole steps long).
Before its reference starts a vehicle waits at its first sample; past its end it aims at its last.
A vehicle's crash geoms (shell, cabin, bumper parts) collide only from its input's start on: the
lead-ins are hypothetical, and two of them may cross each other or an obstacle. The ground is the
first vehicle's (:func:`ground.scene_ground`): the others start on it and the obstacles stand on it.

The MJCF comes from the string builder of :mod:`vehicle`, which writes values to six digits; the
results depend on that rounding (at full precision the stage's trajectories move by ~1e-7 m), so a
move to ``mujoco.MjSpec`` has to keep it or accept new reference results.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from stages.scene import ObstacleSpec
from stages.simulate import bumpers
from stages.simulate.fleet import Fleet
from stages.simulate.ground import GROUND_GEOM, Ground, obstacle_on_ground, scene_ground
from stages.simulate.presets import VehiclePreset, preset_array
from stages.simulate.reference import Reference
from stages.simulate.skid import Skid
from stages.simulate.vehicle import CRASH_FRICTION, BrakeMode, world_mjcf

DEFAULT_TIMESTEP_S = 0.002
DEFAULT_CONTROL_RATE_HZ = 100.0
SETTLE_S = 0.3
"""Suspension settling before the clock starts, with the brakes on, so spawning leaves no bounce."""
MEMORY_SLOTS = 4
"""Rows of controller memory per vehicle in ``mjData.userdata``."""
RELEASED_SLOT = 3
"""The memory row that is 1 once the vehicle has touched another vehicle or an obstacle."""
CRASH_PARTS = ("shell", "cabin", *bumpers.PART_NAMES)
"""A vehicle's geoms that collide with other vehicles and obstacles."""
NEAR_CRASH_M = 1.0
"""Vehicles that come this close to another crash body have their bumpers' yield switched on
(:mod:`bumpers`): checked every control step (10 ms), it is ahead of a closing speed of
MAX_CLOSING_M_S. Two cars side by side in neighbouring lanes (3.5 m apart) are not near."""
MAX_CLOSING_M_S = 100.0
"""The fastest two crash bodies are taken to close on each other (360 km/h)."""
LOOK_AHEAD_M = 10.0
"""Bodies this much farther apart than NEAR_CRASH_M are not looked at again for the control
steps they need to close it at MAX_CLOSING_M_S (10 at 10 ms): a look costs an eighth of a
10-car control step's physics (0.1 of 0.78 ms), and the steps skipped would all have found
nothing near."""
BRUTE_FORCE_VEHICLES = 200
"""Up to this many vehicles the nearness test takes every pair; beyond, a k-d tree's."""
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
"""Everything ``mj_step`` reads: time, positions, velocities, warm start, controls, user data."""
CLOCK_TOLERANCE_S = 1e-6


@dataclass(frozen=True)
class WorldVehicle:
    """A vehicle of a world: its name (the prefix ``name/`` of its MJCF elements), preset and reference."""

    name: str
    preset: VehiclePreset
    reference: Reference
    input_t0_s: float = -math.inf
    """When its input starts (after the lead-in): its crash geoms collide from then on."""


def physics_steps_per_control(timestep_s: float, control_rate_hz: float) -> int:
    """Physics steps in one control step (at least one)."""
    return max(1, round(1.0 / (control_rate_hz * timestep_s)))


def capsule_gap_m(p: np.ndarray, u: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance between segments ``p +- u`` and ``q +- v`` ((k, 2) each: centres and half-axes),
    the closest points of two segments clamped to both (Ericson, Real-Time Collision Detection, 5.1.9)."""
    d1, d2, r = 2 * u, 2 * v, (p - u) - (q - v)
    a, e = np.einsum("ij,ij->i", d1, d1), np.einsum("ij,ij->i", d2, d2)
    b, c, f = np.einsum("ij,ij->i", d1, d2), np.einsum("ij,ij->i", d1, r), np.einsum("ij,ij->i", d2, r)
    denom = a * e - b * b
    s = np.where(denom > 1e-12, np.clip((b * f - c * e) / np.where(denom > 1e-12, denom, 1.0), 0.0, 1.0), 0.0)
    t = np.where(e > 1e-12, (b * s + f) / np.where(e > 1e-12, e, 1.0), 0.0)
    s = np.where(t < 0, np.where(a > 1e-12, np.clip(-c / np.where(a > 1e-12, a, 1.0), 0.0, 1.0), 0.0), s)
    s = np.where(t > 1, np.where(a > 1e-12, np.clip((b - c) / np.where(a > 1e-12, a, 1.0), 0.0, 1.0), 0.0), s)
    t = np.clip(t, 0.0, 1.0)
    return np.linalg.norm((p - u + s[:, None] * d1) - (q - v + t[:, None] * d2), axis=1)


class World:
    """Vehicles and obstacles in one MuJoCo model, compiled once, on one control clock."""

    def __init__(
        self,
        vehicles: Sequence[WorldVehicle],
        obstacles: Sequence[ObstacleSpec] = (),
        timestep_s: float = DEFAULT_TIMESTEP_S,
        control_rate_hz: float = DEFAULT_CONTROL_RATE_HZ,
        brakes: BrakeMode = "abs",
        ground: Ground | None = None,
        crash_friction: float = CRASH_FRICTION,
    ):
        self.vehicles = tuple(vehicles)
        names = [v.name for v in self.vehicles]
        if not names or len(set(names)) < len(names):
            raise ValueError(f"a world needs vehicles of distinct names, not {names}")
        self.nstep = physics_steps_per_control(timestep_s, control_rate_hz)
        self.dt_s = self.nstep * timestep_s
        refs = [v.reference for v in self.vehicles]
        self.t0_s = float(min(r.t_s[0] for r in refs))
        self.start_step = np.array([round((r.t_s[0] - self.t0_s) / self.dt_s) for r in refs])
        for v, k in zip(self.vehicles, self.start_step):
            off_s = v.reference.t_s[0] - self.t0_s - k * self.dt_s
            if abs(v.reference.dt_s - self.dt_s) > CLOCK_TOLERANCE_S or abs(off_s) > CLOCK_TOLERANCE_S:
                raise ValueError(f"vehicle '{v.name}': its reference is off the world's clock of {self.dt_s:g} s steps")
        self.n_steps = int(max(k + len(r) for k, r in zip(self.start_step, refs)))
        self.end_step = int(max(k + r.n_input for k, r in zip(self.start_step, refs))) - 1
        """The last control step of any vehicle's input."""
        self.ground = ground or scene_ground(refs, obstacles)
        spawn_z = [refs[0].z[0], *(float(self.ground.height_at(r.x[0], r.y[0])) for r in refs[1:])]
        poses = [(f"{v.name}/", v.preset, (r.x[0], r.y[0], z), float(r.yaw[0])) for v, r, z in zip(vehicles, refs, spawn_z)]
        self.obstacles = tuple(obstacle_on_ground(self.ground, o) for o in obstacles)
        memory_size = MEMORY_SLOTS * len(refs)
        user_slots = memory_size + bumpers.SET_ROWS * len(refs) * len(bumpers.PART_NAMES)
        self.mjcf = world_mjcf(poses, self.ground, timestep_s, self.obstacles, user_slots, crash_friction)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.fleet = Fleet(self.model, [p[0] for p in poses], [v.preset for v in self.vehicles], brakes)
        self.bumpers = bumpers.Bumpers(self.model, [p[0] for p in poses], [v.preset for v in self.vehicles], memory_size)
        self.tyre_vehicle = np.full(self.model.ngeom, -1)
        """Per geom id, the index of the vehicle whose tyre it is, else -1."""
        self.tyre_vehicle[self.fleet.tyre_geoms] = np.arange(len(refs))[:, None]
        self.skid = Skid(self.model, self.fleet.tyre_geoms, self.tyre_vehicle, self.model.geom(GROUND_GEOM).id)
        self.crash_geoms = np.array([[self.model.geom(f"{v.name}/{part}").id for part in CRASH_PARTS] for v in self.vehicles])
        """(n, len(CRASH_PARTS)): each vehicle's crash geom ids."""
        self.obstacle_geoms = np.array([self.model.geom(f"obstacle/{o.name}").id for o in self.obstacles], dtype=int)
        self.crash_owner = np.full(self.model.ngeom, -1)
        """Per geom id, the crash body it belongs to (vehicles first, then obstacles), else -1."""
        self.crash_owner[self.crash_geoms] = np.arange(len(refs))[:, None]
        self.crash_owner[self.obstacle_geoms] = len(refs) + np.arange(len(self.obstacles))
        presets = [v.preset for v in self.vehicles]
        self.body_offset_m = preset_array(presets, "body_centre_x_m")
        """Per vehicle, its body's centre ahead of its reference point."""
        # every crash body (vehicles, then obstacles) seen from above as a capsule round a segment
        # along its length: half_segment_m each side of its centre, capsule_radius_m round it. A
        # box's segment runs its whole length, so the capsule holds its corners (and overhangs its
        # ends by its half width); a cylinder's is a point.
        sizes = np.array([o.size[:2] for o in self.obstacles]).reshape(-1, 2)
        yaw = np.radians([o.yaw_deg for o in self.obstacles])
        self.obstacle_xy_m = np.array([o.position[:2] for o in self.obstacles]).reshape(-1, 2)
        self.obstacle_axis = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1).reshape(-1, 2)
        across = sizes[:, 1] > sizes[:, 0]  # a box wider than long: its segment runs across
        self.obstacle_axis[across] = self.obstacle_axis[across] @ [[0.0, 1.0], [-1.0, 0.0]]
        is_box = np.array([o.shape == "box" for o in self.obstacles], bool)
        self.capsule_radius_m = np.concatenate([preset_array(presets, "width_m") / 2, sizes.min(axis=1) / 2])
        self.half_segment_m = np.concatenate([preset_array(presets, "length_m") / 2, np.where(is_box, sizes.max(axis=1) / 2, 0.0)])
        self.bounding_radius_m = self.half_segment_m + self.capsule_radius_m
        self.max_radius_m = float(self.bounding_radius_m.max())
        self.crash_bits = self.model.geom_contype[self.crash_geoms].copy()
        self.crash_bodies = self.model.geom_bodyid[self.crash_geoms]
        """(n, len(CRASH_PARTS)): the body of each crash geom (a vehicle's shell and cabin share its chassis)."""
        input_t0_s = np.array([v.input_t0_s for v in self.vehicles])
        self.collides_from_step = np.ceil(np.maximum(input_t0_s - self.t0_s, 0.0) / self.dt_s - 1e-9).astype(int)
        """Per vehicle, the first control step at which its crash geoms collide."""
        self.collides: np.ndarray | None = None
        """Per vehicle, whether its crash geoms collide as the model is now set (None: as compiled)."""
        self.collisions_hold = (0, 0)
        """The control steps ``[from, until)`` over which ``collides`` stays as set (none yet)."""

    def __len__(self) -> int:
        return len(self.vehicles)

    @property
    def end_s(self) -> float:
        """Time of the last control step of any vehicle's input."""
        return self.t0_s + self.dt_s * self.end_step

    def step_at(self, t_s: float) -> int:
        """The control step nearest ``t_s``."""
        return round((t_s - self.t0_s) / self.dt_s)

    def t_s(self, first_step: int, stop_step: int) -> np.ndarray:
        """Times of the control steps ``first_step`` up to (not including) ``stop_step``."""
        return self.t0_s + self.dt_s * np.arange(first_step, stop_step)

    def per_step(self, vehicles: Sequence[int], rows_of: Callable[[WorldVehicle], np.ndarray]) -> np.ndarray:
        """(n_steps, F, len(vehicles)): ``rows_of(vehicle)`` (F rows over its reference's samples) on the clock."""
        tables = []
        for v in vehicles:
            rows = rows_of(self.vehicles[v])
            tables.append(rows[:, np.clip(np.arange(self.n_steps) - self.start_step[v], 0, rows.shape[1] - 1)])
        return np.ascontiguousarray(np.stack(tables, axis=-1).transpose(1, 0, 2))

    def set_collisions(self, k: int) -> None:
        """Let the crash geoms of the vehicles whose input has started by control step ``k`` collide.

        A model parameter, like the brakes: every rollout sets it from its clock before stepping.
        """
        if self.collisions_hold[0] <= k < self.collisions_hold[1]:  # as set: once per control step, keep it cheap
            return
        steps = self.collides_from_step
        started = k >= steps
        # they hold from the last start at or before k to the next one after it
        self.collisions_hold = (int(steps[started].max(initial=np.iinfo(int).min)), int(steps[~started].min(initial=np.iinfo(int).max)))
        self.collides = started  # a new span is a new set of started vehicles: the bits change
        bits = np.where(started[:, None], self.crash_bits, 0)
        self.model.geom_contype[self.crash_geoms] = bits
        self.model.geom_conaffinity[self.crash_geoms] = bits
        # MuJoCo's broadphase admits a body by its own bits (compiled as the OR of its geoms'), not
        # its geoms': with only the geoms switched off, a step of 100 cars took 8.4 ms, against 1.5
        # ms with them on and 1.45 ms with the bodies' bits following (MuJoCo 4.1).
        body_bits = np.zeros(self.model.nbody, self.model.body_contype.dtype)
        np.bitwise_or.at(body_bits, self.crash_bodies, bits)
        self.model.body_contype[self.crash_bodies] = body_bits[self.crash_bodies]
        self.model.body_conaffinity[self.crash_bodies] = body_bits[self.crash_bodies]

    def save_state(self, data: mujoco.MjData) -> np.ndarray:
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, data, state, STATE_SPEC)
        return state

    def load_state(self, data: mujoco.MjData, state: np.ndarray) -> None:
        mujoco.mj_setState(self.model, data, state, STATE_SPEC)
        # the bumpers' yields and spring rests are model parameters that follow the state: all set anew
        self.bumpers.harden(self.model, data, self.near_crash(data))

    def near_crash(self, data: mujoco.MjData, yaw: np.ndarray | None = None) -> np.ndarray:
        """Per vehicle, whether it comes within NEAR_CRASH_M of another vehicle or an obstacle."""
        return self.crash_watch(data, yaw)[0]

    def crash_watch(self, data: mujoco.MjData, yaw: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """Per vehicle, whether it comes within NEAR_CRASH_M of another vehicle or an obstacle,
        and for how many control steps from this one on none can (closing at MAX_CLOSING_M_S, at
        most LOOK_AHEAD_M's worth): a look in that time would find the same. Bounding circles find
        the candidate pairs (every pair up to BRUTE_FORCE_VEHICLES vehicles, a k-d tree beyond),
        capsules along each body's length decide (:func:`capsule_gap_m`). ``yaw``: the vehicles'
        headings, if the caller has them."""
        if yaw is None:
            yaw = self.fleet.state_array(data)[3]
        heading = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        centres = data.qpos[self.fleet.pose_qpos[:, :2]] + self.body_offset_m[:, None] * heading
        points = np.concatenate([centres, self.obstacle_xy_m])
        axes = np.concatenate([heading, self.obstacle_axis]) * self.half_segment_m[:, None]
        n, reach = len(self), NEAR_CRASH_M + LOOK_AHEAD_M + 2 * self.max_radius_m
        if n <= BRUTE_FORCE_VEHICLES:
            offsets = centres[:, None] - points[None]
            i, j = np.nonzero(np.einsum("ijk,ijk->ij", offsets, offsets) < reach**2)
            pairs = np.column_stack([i, j])[i < j]
        else:
            pairs = cKDTree(points).query_pairs(reach, output_type="ndarray")
            pairs = pairs[pairs[:, 0] < n]
        a, b = pairs[:, 0], pairs[:, 1]
        gap = np.linalg.norm(points[a] - points[b], axis=1) - self.bounding_radius_m[a] - self.bounding_radius_m[b]
        close = gap < NEAR_CRASH_M  # bounding circles this close: the capsules decide
        a, b = a[close], b[close]
        gap[close] = capsule_gap_m(points[a], axes[a], points[b], axes[b]) - self.capsule_radius_m[a] - self.capsule_radius_m[b]
        near = np.zeros(len(points), bool)
        near[pairs[gap < NEAR_CRASH_M].ravel()] = True
        spare_m = min(float(gap.min(initial=math.inf)) - NEAR_CRASH_M, LOOK_AHEAD_M)
        return near[:n], 1 + max(int(spare_m / (MAX_CLOSING_M_S * self.dt_s)), 0)

    def crash_contacts(self, data: mujoco.MjData) -> np.ndarray:
        """Indices of the contacts of the last step between two different crash bodies."""
        owner = self.crash_owner[data.contact.geom]
        return np.flatnonzero((owner[:, 0] >= 0) & (owner[:, 1] >= 0) & (owner[:, 0] != owner[:, 1]))

    def memory(self, data: mujoco.MjData) -> np.ndarray:
        """(MEMORY_SLOTS, n): the controllers' memory, a view of ``data.userdata``."""
        return data.userdata[: MEMORY_SLOTS * len(self)].reshape(MEMORY_SLOTS, len(self))

    def start_state(self, speeds_m_s: Sequence[float]) -> np.ndarray:
        """The state at the clock's start: every vehicle at its reference's first pose, settled.

        Each car stands SETTLE_S with its brakes on so its suspension takes the load, is put back
        on its start point at rest, and then moves off at its entry of ``speeds_m_s`` (wheels
        spinning to match). The controllers' memory starts at zero.
        """
        data = mujoco.MjData(self.model)
        fleet, n = self.fleet, len(self)
        self.set_collisions(0)  # lead-ins may start inside each other
        self.skid.set(self.model, data, np.zeros(n, bool))  # no one released yet: every tyre rolls
        x, y, z, yaw = (np.array([getattr(v.reference, c)[0] for v in self.vehicles]) for c in ("x", "y", "z", "yaw"))
        fleet.spawn(data, x, y, z, yaw, np.zeros(n))
        fleet.apply(data, np.zeros(n), np.zeros(n), np.ones(n, bool))
        mujoco.mj_step(self.model, data, nstep=max(1, round(SETTLE_S / self.model.opt.timestep)))
        data.qpos[fleet.pose_qpos[:, 0]] = x
        data.qpos[fleet.pose_qpos[:, 1]] = y
        data.qvel[fleet.root_dofs] = 0.0
        speeds = np.asarray(speeds_m_s, dtype=float)
        moving = np.flatnonzero(speeds > 0)
        settled_z = data.qpos[fleet.pose_qpos[moving, 2]]
        fleet.spawn(data, x[moving], y[moving], settled_z, yaw[moving], speeds[moving], moving)
        data.time = self.t0_s
        return self.save_state(data)
