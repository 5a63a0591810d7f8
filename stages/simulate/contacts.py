"""Crash contacts (paper section 5): who touches whom, and the events ``simulate/collisions.json`` reports.

Every geom that can take part in a crash belongs to a *crash body*: a vehicle's shell, cabin and
bumper parts to the vehicle, an obstacle's geom to the obstacle. After each physics step the
contacts of ``mjData.contact`` are read as one array: a contact between two different crash
bodies is a crash contact (tyre-ground contacts and everything else are ignored). MuJoCo's
``mjData`` after ``mj_step`` describes the state at the step's start (its collisions, its
``cvel``) and the constraint forces that then acted over the step, so a step's contact forces,
its contact list and ``mj_subtreeVel``'s centre-of-mass velocities belong together.

An event is a pair of bodies in contact from first touch to separation; gaps shorter than
MERGE_GAP_STEPS physics steps are one event. Per event: the force of every contact from
``mj_contactForce`` turned into the world frame (``contact.frame`` rows are the contact axes, the
normal pointing from geom1 to geom2, the force the one geom1 exerts on geom2), summed per step
(peak force) and times the timestep (impulse); the contact point and normal weighted by the normal
impulse; and each vehicle's delta-V from its centre of mass velocity at the step before first
contact to the one just after separation (``../shared/notes/mujoco-crash.md``: the momentum
change, not the summed impulse, which left out the tyres' share). The principal direction of force
(PDOF) is the direction the impulse on a vehicle comes from in its own frame: 0 deg from straight
ahead, positive clockwise seen from above, as reconstructionists report it, and its clock position.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from stages.simulate.world import World

MERGE_GAP_STEPS = 5
"""Physics steps without contact that still belong to one event (10 ms at 2 ms)."""
MS_TO_KMH = 3.6


def pdof_deg(impulse_body_xy: np.ndarray) -> float:
    """Principal direction of force of an impulse in the vehicle's frame: where it comes from,
    0 deg from straight ahead, positive clockwise (90 deg from the right), in [0, 360)."""
    return math.degrees(math.atan2(impulse_body_xy[1], -impulse_body_xy[0])) % 360.0


def clock_position(pdof: float) -> int:
    """The PDOF as a clock position, 12 straight ahead, 3 from the right."""
    return (round(pdof / 30.0) - 1) % 12 + 1


@dataclass
class _Event:
    a: int
    b: int
    first_step: int
    last_step: int
    t_first_s: float
    v_before: np.ndarray
    """(2, 3): the two bodies' centre of mass velocities at the step before first contact."""
    yaw_before_rad: np.ndarray
    """(2,): the two bodies' headings at first contact (0 for an obstacle)."""
    v_after: np.ndarray | None = None
    t_separation_s: float | None = None
    geoms: set = field(default_factory=set)
    impulse_ns: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """On body b (body a takes the opposite), N s."""
    peak_force_n: float = 0.0
    point_weighted: np.ndarray = field(default_factory=lambda: np.zeros(3))
    normal_weighted: np.ndarray = field(default_factory=lambda: np.zeros(3))
    weight_ns: float = 0.0


class ContactMonitor:
    """Watches a world's crash contacts step by step; :meth:`observe` after each ``mj_step``."""

    def __init__(self, world: World):
        model = world.model
        n = len(world)
        self.model = model
        self.names = [v.name for v in world.vehicles] + [o.name for o in world.obstacles]
        self.owner = np.full(model.ngeom, -1)
        """Per geom id, the crash body it belongs to (vehicles first, then obstacles), else -1."""
        self.owner[world.crash_geoms] = np.arange(n)[:, None]
        self.owner[world.obstacle_geoms] = n + np.arange(len(world.obstacles))
        self.n_vehicles = n
        self.chassis = np.array([model.body(f"{v.name}/chassis").id for v in world.vehicles])
        self.mass_kg = model.body_subtreemass[self.chassis]
        self.force = np.zeros(6)
        self.open: dict[tuple[int, int], _Event] = {}
        self.events: list[_Event] = []
        self.active = n + len(world.obstacles) > 1
        """Whether two crash bodies exist at all; a lone vehicle is never watched."""

    def _velocities(self, data: mujoco.MjData, a: int, b: int) -> np.ndarray:
        return np.array([data.subtree_linvel[self.chassis[i]] if i < self.n_vehicles else np.zeros(3) for i in (a, b)])

    def _headings(self, data: mujoco.MjData, a: int, b: int) -> np.ndarray:
        yaws = []
        for i in (a, b):
            w, x, y, z = data.xquat[self.chassis[i]] if i < self.n_vehicles else (1.0, 0.0, 0.0, 0.0)
            yaws.append(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        return np.array(yaws)

    def observe(self, data: mujoco.MjData, step: int) -> np.ndarray | None:
        """Record the crash contacts of the step just taken; the vehicles in one, or None if none."""
        geom = data.contact.geom
        owner = self.owner[geom]
        crash = np.flatnonzero((owner[:, 0] >= 0) & (owner[:, 1] >= 0) & (owner[:, 0] != owner[:, 1]))
        if crash.size == 0 and not self.open:
            return None
        mujoco.mj_subtreeVel(self.model, data)
        h, t_s = self.model.opt.timestep, data.time - self.model.opt.timestep
        step_force: dict[tuple[int, int], np.ndarray] = {}
        for i in crash:
            o1, o2 = owner[i]
            pair = (min(o1, o2), max(o1, o2))
            event = self.open.get(pair)
            if event is None:
                event = self.open[pair] = _Event(
                    *pair, step, step, t_s, self._velocities(data, *pair), self._headings(data, *pair)
                )
            event.last_step, event.v_after, event.t_separation_s = step, None, None
            contact = data.contact[i]
            mujoco.mj_contactForce(self.model, data, i, self.force)
            frame = contact.frame.reshape(3, 3)
            sign = 1.0 if o2 == pair[1] else -1.0  # the force on body b
            world_force = sign * (frame.T @ self.force[:3])
            step_force[pair] = step_force.get(pair, 0.0) + world_force
            normal_impulse = abs(self.force[0]) * h
            event.point_weighted += normal_impulse * contact.pos
            event.normal_weighted += normal_impulse * sign * frame[0]
            event.weight_ns += normal_impulse
            event.geoms.update(mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in geom[i])
        for pair, force in step_force.items():
            event = self.open[pair]
            event.impulse_ns += force * h
            event.peak_force_n = max(event.peak_force_n, float(np.linalg.norm(force)))
        for pair, event in list(self.open.items()):
            if event.last_step == step:
                continue
            if event.v_after is None:  # the first step after the last contact
                event.v_after, event.t_separation_s = self._velocities(data, *pair), t_s
            if step - event.last_step > MERGE_GAP_STEPS:
                self.events.append(self.open.pop(pair))
        touching = owner[crash].ravel()
        return np.unique(touching[touching < self.n_vehicles])

    def close(self, data: mujoco.MjData) -> None:
        """End the events still open when the rollout ends (their separation stays unknown)."""
        if self.open:
            mujoco.mj_subtreeVel(self.model, data)
        for pair, event in self.open.items():
            if event.v_after is None:
                event.v_after = self._velocities(data, *pair)
            self.events.append(event)
        self.open = {}

    def report(self) -> list[dict]:
        """The events as ``collisions.json`` entries, in order of first contact."""
        return [self._entry(e) for e in sorted(self.events, key=lambda e: (e.t_first_s, e.a, e.b))]

    def _entry(self, e: _Event) -> dict:
        weight = max(e.weight_ns, 1e-12)
        normal = e.normal_weighted / max(np.linalg.norm(e.normal_weighted), 1e-12)
        vehicles = {}
        for side, body, impulse in ((0, e.a, -e.impulse_ns), (1, e.b, e.impulse_ns)):
            if body >= self.n_vehicles:
                continue
            dv = e.v_after[side] - e.v_before[side]
            c, s = math.cos(e.yaw_before_rad[side]), math.sin(e.yaw_before_rad[side])
            body_xy = np.array([c * impulse[0] + s * impulse[1], -s * impulse[0] + c * impulse[1]])
            pdof = pdof_deg(body_xy)
            vehicles[self.names[body]] = {
                "mass_kg": float(self.mass_kg[body]),
                "delta_v_m_s": dv.tolist(),
                "delta_v_magnitude_m_s": float(np.linalg.norm(dv)),
                "delta_v_kmh": float(np.linalg.norm(dv) * MS_TO_KMH),
                "impulse_ns": impulse.tolist(),
                "pdof_deg": pdof,
                "pdof_clock": clock_position(pdof),
            }
        return {
            "t_first_contact_s": e.t_first_s,
            "t_separation_s": e.t_separation_s,
            "bodies": [self.names[e.a], self.names[e.b]],
            "geoms": sorted(e.geoms),
            "contact_point_enu_m": (e.point_weighted / weight).tolist(),
            "normal_enu": normal.tolist(),
            "peak_force_n": e.peak_force_n,
            "impulse_ns": float(np.linalg.norm(e.impulse_ns)),
            "vehicles": vehicles,
        }
