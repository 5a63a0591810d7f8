"""The ground truth a sample clip ships: every vehicle's trajectory, the ego camera's poses,
the GPS error the generator added, and the crash facts. Read by tests and the benchmark."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stages.artifacts import Table, read_table
from stages.geometry import pose_from_quaternion
from stages.trajectory import Trajectory


@dataclass(frozen=True)
class CameraTruth:
    t_s: np.ndarray
    world_from_cam: np.ndarray
    """(frames, 4, 4) poses of the ego camera, OpenCV axes."""


def camera_truth(clip: Path) -> CameraTruth:
    table = read_table(Path(clip) / "camera_ground_truth.csv")
    quat = np.column_stack([table[k] for k in ("qw", "qx", "qy", "qz")])
    return CameraTruth(table["t_s"], pose_from_quaternion(quat, np.column_stack([table[k] for k in ("x", "y", "z")])))


def vehicle_truth(clip: Path, vehicle: str = "ego", until_first_contact: bool = False) -> Trajectory:
    """A vehicle's true trajectory; with ``until_first_contact``, only up to its crash."""
    table = read_table(Path(clip) / "ground_truth.csv")
    rows = table["vehicle"] == vehicle
    traj = Trajectory(*(table[k][rows] for k in ("t_s", "x", "y", "z", "yaw", "speed")))
    crash = crash_facts(clip)
    if until_first_contact and crash and crash.get("first_contact_t_s") is not None:
        traj = traj.until(float(crash["first_contact_t_s"]))
    return traj


def gps_truth(clip: Path) -> Table:
    return read_table(Path(clip) / "gps_truth.csv")


def crash_facts(clip: Path) -> dict | None:
    path = Path(clip) / "crash.json"
    return json.loads(path.read_text()) if path.exists() else None
