"""The crashed bodies (paper section 5): each vehicle's mesh skinned to its bumper parts' poses.

A vehicle's visual body (:mod:`body_mesh`) is skinned to seven bones, the chassis and the six
bumper parts of :mod:`bumpers` in the same order. A part's pose in the chassis frame is its
MuJoCo body's: its slide along x (inward by its crush) and its turn about z about its own origin,
so a point fixed to the part moves to ``o + s x + R_z (p - o)`` (:func:`skinning.pivot_poses`).
Dual quaternion skinning (paper eq. 6) keeps a twisted part's volume; linear blend skinning
(eq. 5) is there to compare with. The body at the end of a run is posed by each part's final
crush and turn: the permanent set, since a part held by its crush resistance does not spring back.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np

from stages.scene import plain_name
from stages.simulate import bumpers
from stages.simulate.body_mesh import BodyMesh, car_mesh
from stages.simulate.presets import VehiclePreset
from stages.simulate.skinning import axis_angle_quaternion, dual_quaternion, export_glb, linear_blend, pivot_poses

Skinning = Literal["dqs", "lbs"]
"""``dqs``: dual quaternion skinning (keeps volume); ``lbs``: linear blend skinning (for comparison)."""
SKIN = {"dqs": dual_quaternion, "lbs": linear_blend}


def bone_poses(p: VehiclePreset, crush_m: np.ndarray, turn_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The seven bones' rotations (7, 4) and translations (7, 3) for the parts' crush and turn (6,)."""
    origins = np.column_stack([bumpers.part_origins_xy_m(p), np.zeros(len(bumpers.PART_NAMES))])  # z 0: turns are about z
    posed = origins + np.outer(bumpers.PART_INWARD * np.asarray(crush_m), [1.0, 0.0, 0.0])
    turns = np.stack([axis_angle_quaternion([0.0, 0.0, 1.0], a) for a in np.asarray(turn_rad)])
    rotations, translations = pivot_poses(origins, posed, turns)
    return np.vstack([[1.0, 0.0, 0.0, 0.0], rotations]), np.vstack([np.zeros(3), translations])


def deformed_vertices(
    mesh: BodyMesh, p: VehiclePreset, crush_m: np.ndarray, turn_rad: np.ndarray, skinning: Skinning = "dqs"
) -> np.ndarray:
    """The body's vertices (V, 3, chassis frame) with its parts crushed and turned as given."""
    return SKIN[skinning](mesh.vertices, mesh.weights, *bone_poses(p, crush_m, turn_rad))


def write_meshes(folder: Path, vehicles: dict[str, tuple[VehiclePreset, np.ndarray, np.ndarray]], skinning: Skinning) -> list[Path]:
    """``folder/<vehicle>.glb`` for each ``name -> (preset, final crush, final turn)``: its body at the end."""
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, (preset, crush_m, turn_rad) in vehicles.items():
        mesh = car_mesh(preset)
        vertices = deformed_vertices(mesh, preset, crush_m, turn_rad, skinning)
        written.append(export_glb(folder / f"{plain_name(name)}.glb", vertices, mesh.faces))
    return written
