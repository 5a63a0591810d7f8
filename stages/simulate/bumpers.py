"""Yielding bumpers (paper section 5): three parts at each end of a car that crush and stay crushed.

Each end (front, rear) carries three parts across its width (left, centre, right), each on its own
sliding joint (along the car's x axis, into the car) and turning joint (about z). A part is held by
the crush resistance of the structure behind it, modelled as dry friction on its joints (MuJoCo's
joint friction loss, a constraint like the brakes): below its yield force it does not move; past
it, it moves, and where it stops it stays, since nothing pushes it back. Its rest position (its
permanent set) is therefore simply where it is, so the crush needs no state beyond ``qpos`` and a
rollout from a saved state continues it exactly. The yield is switched on only for the vehicles
near a crash (within ``world.NEAR_CRASH_M`` of another crash body, :meth:`World.near_crash`); elsewhere a
spring holds each part at its set: 12 friction rows a car fewer for the solver, which made a
100-car scene ~30 % slower when always on. Nothing elastic is left: the crash contacts are as
stiff as a 2 ms step allows and critically damped, so the crash is plastic (restitution ~0,
measured; real cars rebound at 0.1-0.2 at moderate speeds, ``../shared/notes/mujoco-crash.md``).

The yield force hardens with the crush as in Campbell's crush model (K. Campbell, "Energy basis
for collision severity", SAE 740565, 1974), the basis of CRASH3 and of the stiffness coefficients
reconstructionists derive from crash tests: a structure of width ``w`` crushed by ``C`` resists with
``F = w (A + B C)``. A part's share is its width's; its turning joint yields at that force times
half the part's width. The presets' A and B (``VehiclePreset.crush_*``) are representative of
passenger-car fronts and rears in NHTSA tests: the sedan at 56 km/h into a rigid wall crushes
0.38 m in the simulation (Campbell's energy balance alone: 0.43 m), as such cars do. A part crushes at most to ``crush_depth_m`` (its joint's range),
which stops it short of the wheel behind it.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:  # presets.py imports this module (the parts' count)
    from stages.simulate.presets import VehiclePreset

ENDS = ("front", "rear")
PARTS = ("left", "centre", "right")
PART_NAMES = tuple(f"bumper_{end}_{part}" for end in ENDS for part in PARTS)
"""Every part's name under its vehicle's prefix, front parts first, each end left to right."""
INWARD = {"front": -1.0, "rear": 1.0}
"""The sign of a part's slide that crushes it: a front part moves back (-x), a rear one forward."""
PART_INWARD = np.repeat([INWARD[end] for end in ENDS], len(PARTS))
"""INWARD of each part, in PART_NAMES order."""
THICKNESS_M = 0.12
"""Depth of a part's box along the car."""
WHEEL_CLEARANCE_M = 0.06
"""What is left between a fully crushed part and the tyre behind it: the joint's limit is a soft
constraint, and a 20 m/s barrier hit pushed the sedan's parts 3 cm past it."""
MAX_CRUSH_M = 0.6
SET_ROWS = 2
"""Rows of a vehicle's bumper sets in ``mjData.userdata``: each part's slide and turn."""


def part_centre_y_m(p: VehiclePreset) -> np.ndarray:
    """y of each part's centre, left (+y) to right."""
    return np.array([1.0, 0.0, -1.0]) * p.width_m / 3


def crush_depth_m(p: VehiclePreset, end: str) -> float:
    """How far a part at ``end`` can crush before it meets the wheel behind it."""
    overhang = p.front_overhang_m if end == "front" else p.rear_overhang_m
    return float(np.clip(overhang - p.wheel_radius_m - THICKNESS_M - WHEEL_CLEARANCE_M, 0.05, MAX_CRUSH_M))


def part_origins_xy_m(p: VehiclePreset) -> np.ndarray:
    """(6, 2): each part's body origin at rest in the chassis frame, in PART_NAMES order: the
    middle of its box, THICKNESS_M deep at the car's end."""
    x = [end_x_m(p, end) + INWARD[end] * THICKNESS_M / 2 for end in ENDS]
    return np.array([(x_end, y) for x_end in x for y in part_centre_y_m(p)])


def end_x_m(p: VehiclePreset, end: str) -> float:
    """x of the car's outer face at ``end`` from the reference point (rear axle)."""
    return p.wheelbase_m + p.front_overhang_m if end == "front" else -p.rear_overhang_m


def crush_coefficients(p: VehiclePreset, end: str) -> tuple[float, float]:
    """Campbell's A (N per metre of width) and B (N per metre of width per metre of crush) at ``end``."""
    return (p.crush_front_a_n_m, p.crush_front_b_n_m2) if end == "front" else (p.crush_rear_a_n_m, p.crush_rear_b_n_m2)


def crush_from_slide_m(slide_m: np.ndarray) -> np.ndarray:
    """Each part's crush into the car (m, >= 0) from its slide joint's position, parts on the last axis."""
    return np.maximum(slide_m * PART_INWARD, 0.0)


class Bumpers:
    """The bumper parts of a compiled world's vehicles, their joints gathered into (n, 6) arrays
    in :data:`PART_NAMES` order."""

    def __init__(self, model: mujoco.MjModel, prefixes: Sequence[str], presets: Sequence[VehiclePreset], user_offset: int):
        """``user_offset``: where in ``mjData.userdata`` the parts' sets begin (SET_ROWS x n x 6)."""
        self.user_offset = user_offset
        self.yielding = True
        """Whether some part's yield may be on in the model (so a rollout sets them after each physics step)."""
        slide = [[model.joint(f"{name}{part}_slide") for part in PART_NAMES] for name in prefixes]
        turn = [[model.joint(f"{name}{part}_turn") for part in PART_NAMES] for name in prefixes]
        self.slide_qpos = np.array([[j.qposadr[0] for j in row] for row in slide]).reshape(-1, len(PART_NAMES))
        self.turn_qpos = np.array([[j.qposadr[0] for j in row] for row in turn]).reshape(-1, len(PART_NAMES))
        self.part_qpos = np.stack([self.slide_qpos, self.turn_qpos])
        """(2, n, 6): the slide and the turn joints' positions, for logging both in one read."""
        self.slide_dofs = np.array([[j.dofadr[0] for j in row] for row in slide]).reshape(-1, len(PART_NAMES))
        self.turn_dofs = np.array([[j.dofadr[0] for j in row] for row in turn]).reshape(-1, len(PART_NAMES))
        width = np.array([[p.width_m / 3] * len(PART_NAMES) for p in presets]).reshape(-1, len(PART_NAMES))
        coefficients = np.array([[crush_coefficients(p, end) for end in ENDS for _ in PARTS] for p in presets])
        coefficients = coefficients.reshape(-1, len(PART_NAMES), 2)
        self.yield_n = width * coefficients[..., 0]
        """(n, 6): each part's yield force before any crush (N)."""
        self.hardening_n_m = width * coefficients[..., 1]
        """(n, 6): how much each metre of crush raises it (N/m)."""
        self.lever_m = width / 2

    def crush_m(self, data: mujoco.MjData) -> np.ndarray:
        """(n, 6): each part's crush into the car (m, >= 0)."""
        return crush_from_slide_m(data.qpos[self.slide_qpos])

    def sets(self, data: mujoco.MjData) -> np.ndarray:
        """(SET_ROWS, n, 6): each part's set (slide, turn), a view of ``data.userdata``: state, so a
        rollout from a saved state continues exactly."""
        size = SET_ROWS * self.slide_qpos.size
        return data.userdata[self.user_offset : self.user_offset + size].reshape(SET_ROWS, *self.slide_qpos.shape)

    def harden(self, model: mujoco.MjModel, data: mujoco.MjData, near: np.ndarray) -> None:
        """Switch on the yield of the parts of the vehicles ``near`` a crash (bool, one entry a
        vehicle) at ``w (A + B C)`` for their crush, and move their set to where they are; switch
        it off for the rest, whose hold spring keeps them at their set. Model parameters that
        follow the state: every rollout sets them on loading a state and after each physics step
        with a vehicle near or :attr:`yielding` (else they stand as they are)."""
        self.yielding = bool(near.any())
        force = np.where(near[:, None], self.yield_n + self.hardening_n_m * self.crush_m(data), 0.0)
        model.dof_frictionloss[self.slide_dofs] = force
        model.dof_frictionloss[self.turn_dofs] = force * self.lever_m
        sets = self.sets(data)
        sets[0, near], sets[1, near] = data.qpos[self.slide_qpos[near]], data.qpos[self.turn_qpos[near]]
        model.qpos_spring[self.slide_qpos], model.qpos_spring[self.turn_qpos] = sets
