"""The control loop: a world run on from a saved state, every vehicle's commands at once.

Each control step reads every vehicle's state (arrays with one entry a vehicle), asks each
controller for the commands of its vehicles (arrays again: no loop over vehicles), applies them
and steps the physics ``world.nstep`` times. The controllers keep their memory in the world's
``mjData`` (see :mod:`world`), so a rollout from the state another one ended in continues it
exactly: a run split anywhere gives the same samples as the run in one piece.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from stages.simulate.actuation import Commands
from stages.simulate.vehicle import VehicleStates
from stages.simulate.world import World
from stages.trajectory import Trajectory

X, SPEED = 0, 4
"""Rows of :meth:`Fleet.state_array` that tell a diverged simulation."""
STEER, TORQUE, PENETRATION = 6, 7, 8
"""Rows of the log after the six state rows."""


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


@dataclass(frozen=True)
class Rollout:
    drives: tuple[Drive, ...]
    """One a vehicle, in the world's order."""
    diverged: bool
    """The physics became non-finite; the drives end where it did."""
    state: np.ndarray
    """The world's state after the last step: a rollout from it continues this one."""


def _groups(world: World, controllers: Sequence[Controller]) -> list[tuple[Controller, np.ndarray]]:
    groups = [(c, np.asarray(c.vehicles, dtype=int)) for c in controllers]
    driven = np.sort(np.concatenate([idx for _, idx in groups])) if groups else np.array([], int)
    if not np.array_equal(driven, np.arange(len(world))):
        raise ValueError(f"the controllers drive vehicles {driven.tolist()}; every one of 0..{len(world) - 1} once")
    return groups


def rollout(world: World, state: np.ndarray, controllers: Sequence[Controller], t_end_s: float) -> Rollout:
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
    log = np.full((stop - first, PENETRATION + 1, n), np.nan)
    done, diverged = 0, False
    for k in range(first, stop):
        s = fleet.state_array(data)
        if not np.isfinite(s[[X, SPEED]]).all():
            diverged = True
            break
        for controller, idx in groups:
            mem = memory[:, idx]
            steer[idx], torque[idx], hold[idx] = controller.command(k, VehicleStates(*s[:, idx]), mem)
            memory[:, idx] = mem
        fleet.apply(data, steer, torque, hold)
        mujoco.mj_step(world.model, data, nstep=world.nstep)
        row = log[done]
        row[:STEER] = s
        row[STEER], row[TORQUE], row[PENETRATION] = steer, torque, world.penetration_m(data)
        done += 1
    t_s, log = world.t_s(first, first + done), log[:done]
    drives = tuple(
        Drive(
            t_s=t_s, x=log[:, 0, v], y=log[:, 1, v], z=log[:, 2, v], yaw=np.unwrap(log[:, 3, v]), speed=log[:, 4, v],
            yaw_rate_rad_s=log[:, 5, v], steer_rad=log[:, STEER, v], torque_nm=log[:, TORQUE, v],
            penetration_m=log[:, PENETRATION, v],
        )  # fmt: skip
        for v in range(n)
    )
    return Rollout(drives, diverged, world.save_state(data))
