"""The control loop: a world run on from a saved state, every vehicle's commands at once.

Each control step reads every vehicle's state (arrays with one entry a vehicle), asks each
controller for the commands of its vehicles (arrays again: no loop over vehicles), applies them
and steps the physics ``world.nstep`` times. The controllers keep their memory in the world's
``mjData`` (see :mod:`world`), so a rollout from the state another one ended in continues it
exactly: a run split anywhere gives the same samples as the run in one piece (a contact event
open at the split is reported by both halves as two).

Release at contact (DESIGN.md "Release at contact"): after every physics step the crash contacts
are read (:mod:`contacts`); from a vehicle's first one its driver no longer follows the input but
does what ``after_contact`` says: ``brake`` (every wheel locked, steering held: the car skids,
:mod:`skid`, its friction following every physics step), ``roll`` (no torque, steering held) or
``hold`` (keep following, for comparison). A world with fewer than two crash bodies, or with no
two bodies near each other (``world.NEAR_CRASH_M``) and none skidding, is stepped ``nstep`` at a
time, unwatched.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import mujoco
import numpy as np

from stages.simulate.actuation import STEER_SLOT, Commands
from stages.simulate.bumpers import crush_from_slide_m
from stages.simulate.compiled import compiled
from stages.simulate.contacts import ContactMonitor
from stages.simulate.fleet import VehicleStates
from stages.simulate.ground import deepest_tyre_contacts_m
from stages.simulate.world import RELEASED_SLOT, World
from stages.trajectory import Trajectory

STEER, TORQUE, PENETRATION, RELEASED = 6, 7, 8, 9
"""Rows of the log after the six state rows."""
AfterContact = Literal["brake", "roll", "hold"]


class Controller(Protocol):
    vehicles: np.ndarray
    """The world indices of the vehicles it drives."""

    def command(self, k: int, s: VehicleStates, memory: np.ndarray) -> Commands:
        """Commands at control step ``k`` for states ``s``; updates ``memory`` (one column a vehicle)."""


@dataclass(frozen=True)
class Drive(Trajectory):
    """One vehicle's simulated run at the control rate: its reference point's path (yaw unwrapped)
    and what drove it. Sample ``i`` is the state before a control step, the commands of that step,
    and the penetration after it."""

    yaw_rate_rad_s: np.ndarray
    steer_rad: np.ndarray
    """Commanded bicycle steering angle."""
    torque_nm: np.ndarray
    """Commanded drive (> 0) or brake (< 0) torque, summed over the wheels."""
    penetration_m: np.ndarray
    """Deepest tyre penetration into the ground after each control step (sampled at the control rate)."""
    released: np.ndarray
    """Whether the driver had been released at a contact before the step (bool)."""
    bumper_crush_m: np.ndarray
    """(T, 6): each bumper part's crush after the step (:data:`bumpers.PART_NAMES` order)."""
    bumper_turn_rad: np.ndarray
    """(T, 6): each bumper part's turn about z after the step."""

    @property
    def release_t_s(self) -> float | None:
        """The first control step after its first contact, or None."""
        return float(self.t_s[np.argmax(self.released)]) if self.released.any() else None


@dataclass(frozen=True)
class Rollout:
    drives: tuple[Drive, ...]
    """One a vehicle, in the world's order."""
    diverged: bool
    """The physics became non-finite; the drives end where it did."""
    state: np.ndarray
    """The world's state after the last step: a rollout from it continues this one."""
    collisions: list[dict]
    """The contact events (``simulate/collisions.json`` entries, see :mod:`contacts`)."""


def _groups(world: World, controllers: Sequence[Controller]) -> list[tuple[Controller, np.ndarray | slice]]:
    """Each controller with the indices of its vehicles; a slice of all when one drives them all
    in order, so that its states and memory are views, not copies, at every step."""
    groups = [(c, np.asarray(c.vehicles, dtype=int)) for c in controllers]
    driven = np.sort(np.concatenate([idx for _, idx in groups])) if groups else np.array([], int)
    if not np.array_equal(driven, np.arange(len(world))):
        raise ValueError(f"the controllers drive vehicles {driven.tolist()}; every one of 0..{len(world) - 1} once")
    if len(groups) == 1 and np.array_equal(groups[0][1], driven):
        return [(groups[0][0], slice(None))]
    return groups


def _release(world: World, after_contact: AfterContact, released: np.ndarray, held_steer: np.ndarray,
             memory: np.ndarray, steer: np.ndarray, torque: np.ndarray, hold: np.ndarray) -> None:
    """Replace the commands of the ``released`` vehicles by what ``after_contact`` says (in place)."""
    if after_contact == "hold" or not released.any():
        return
    steer[released] = memory[STEER_SLOT, released] = held_steer[released]
    braking = after_contact == "brake"
    hold[released] = braking  # every wheel locked: the post-impact skid of reconstruction practice
    torque[released] = -world.fleet.max_brake_nm.sum(axis=1)[released] if braking else 0.0


def _physics(world: World, data: mujoco.MjData, monitor: ContactMonitor, k: int, memory: np.ndarray, near: np.ndarray,
             any_near: bool, skid: bool) -> bool:
    """One control step of physics with the vehicles ``near`` a crash watched (``any_near``: one
    is); vehicles in a crash contact are marked released, and with ``skid`` the released ones
    skid (:mod:`skid`: its forces follow every physics step). Whether the step was watched."""
    if any_near or world.bumpers.yielding:
        world.bumpers.harden(world.model, data, near)
    watch = any_near or monitor.open
    if not (watch or (skid and world.skid.on.any())):  # nothing can touch or skid within the step
        mujoco.mj_step(world.model, data, nstep=world.nstep)
        return False
    for i in range(world.nstep):
        mujoco.mj_step(world.model, data)
        if any_near:
            world.bumpers.harden(world.model, data, near)
        if watch:
            memory[RELEASED_SLOT, monitor.observe(data, k * world.nstep + i)] = 1.0
        if skid:
            world.skid.follow(world.model, data, memory[RELEASED_SLOT] > 0)
    return watch


@compiled
def log_step(row, parts_row, steer, torque, released, contact_geom, contact_dist, tyre_vehicle, part_qpos, qpos):
    """After a control step's physics, its row of the log (the state rows are already there) and
    the bumper parts' slide and turn (``part_qpos`` the parts' qpos addresses, ``parts_row`` alike)."""
    penetration = deepest_tyre_contacts_m(contact_geom, contact_dist, tyre_vehicle, len(steer))
    for v in range(len(steer)):
        row[STEER, v], row[TORQUE, v], row[PENETRATION, v], row[RELEASED, v] = steer[v], torque[v], penetration[v], released[v]
    parts, addresses = parts_row.reshape(parts_row.size), part_qpos.reshape(part_qpos.size)
    for i in range(len(addresses)):
        parts[i] = qpos[addresses[i]]


def rollout(
    world: World,
    state: np.ndarray,
    controllers: Sequence[Controller],
    t_end_s: float,
    after_contact: AfterContact = "brake",
) -> Rollout:
    """Run ``world`` from ``state`` through the control step at ``t_end_s``, driven by ``controllers``.

    The first sample is the control step at the state's time; a rollout from the returned
    ``state`` continues with the step after ``t_end_s``.
    """
    groups = _groups(world, controllers)
    data = mujoco.MjData(world.model)
    world.load_state(data, state)
    first, stop = world.step_at(data.time), world.step_at(t_end_s) + 1
    if not 0 <= first <= stop <= world.n_steps:
        raise ValueError(f"steps {first}..{stop - 1} are outside the world's clock of {world.n_steps} steps")
    fleet, memory, n = world.fleet, world.memory(data), len(world)
    steer, torque, hold = np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool)
    log = np.full((stop - first, RELEASED + 1, n), np.nan)
    parts = np.full((stop - first, *world.bumpers.part_qpos.shape), np.nan)  # slide, turn
    monitor = ContactMonitor(world)
    done, diverged = 0, False
    near, look_at = np.zeros(n, bool), first if monitor.active else stop  # a lone vehicle is never near
    any_near, released = False, memory[RELEASED_SLOT] > 0
    skid = after_contact == "brake"
    world.skid.set(world.model, data, released & skid)
    addresses = world.tyre_vehicle, world.bumpers.part_qpos
    any_released = bool(released.any())  # it changes only in a watched step; until then none are
    for k in range(first, stop):
        s = log[done, :STEER]  # the state is read into its row of the log
        if not fleet.read_states(data, s):
            diverged = True
            break
        if any_released:
            released, held_steer = memory[RELEASED_SLOT] > 0, memory[STEER_SLOT].copy()
        for controller, idx in groups:
            mem = memory[:, idx]
            steer[idx], torque[idx], hold[idx] = controller.command(k, VehicleStates(*s[:, idx]), mem)
            if not isinstance(idx, slice):  # a copy, not a view
                memory[:, idx] = mem
        if any_released:
            _release(world, after_contact, released, held_steer, memory, steer, torque, hold)
        fleet.apply(data, steer, torque, hold)
        world.set_collisions(k)
        if k >= look_at:
            near, clear_steps = world.crash_watch(data, s[3])
            any_near, look_at = bool(near.any()), k + clear_steps
        watched = _physics(world, data, monitor, k, memory, near, any_near, skid)
        contact = data.contact
        log_step(log[done], parts[done], steer, torque, released, contact.geom, contact.dist, *addresses, data.qpos)
        done += 1
        any_released = any_released or (watched and bool((memory[RELEASED_SLOT] > 0).any()))
    monitor.close(data)
    t_s, log, parts = world.t_s(first, first + done), log[:done], parts[:done]
    parts[:, 0] = crush_from_slide_m(parts[:, 0])
    drives = tuple(
        Drive(
            t_s=t_s, x=log[:, 0, v], y=log[:, 1, v], z=log[:, 2, v], yaw=np.unwrap(log[:, 3, v]), speed=log[:, 4, v],
            yaw_rate_rad_s=log[:, 5, v], steer_rad=log[:, STEER, v], torque_nm=log[:, TORQUE, v],
            penetration_m=log[:, PENETRATION, v], released=log[:, RELEASED, v] > 0,
            bumper_crush_m=parts[:, 0, v], bumper_turn_rad=parts[:, 1, v],
        )  # fmt: skip
        for v in range(n)
    )
    return Rollout(drives, diverged, world.save_state(data), monitor.report())
