"""The road surface under a trajectory, and how deep the tyres sink into it (paper section 4.4).

A trajectory's ``z`` is the road height under its reference point (the rear-axle centre on the
ground). Where it is flat the ground is a plane; where it climbs and falls the ground is a MuJoCo
height field over the path's bounding box whose every cell takes the height of the nearest path
sample, so the road is level across its width and follows the input along it: gravity then acts
on the simulated car as on the real road.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial import cKDTree

GROUND_GEOM = "ground"
FLAT_TOLERANCE_M = 0.05
"""A path whose heights span less than this is driven on a plane: a height field adds nothing."""


@dataclass(frozen=True)
class Ground:
    """A plane at ``base_z_m``, or a height field of ``heights_m`` (rows along +y) over a box."""

    base_z_m: float
    heights_m: np.ndarray | None = None
    centre_xy_m: tuple[float, float] = (0.0, 0.0)
    half_size_xy_m: tuple[float, float] = (0.0, 0.0)

    @property
    def is_flat(self) -> bool:
        return self.heights_m is None

    def mjcf_asset(self) -> str:
        """The ``<hfield>`` asset element (empty for a plane)."""
        if self.is_flat:
            return ""
        h = self.heights_m
        span = max(float(h.max() - h.min()), 1e-6)
        # MJCF lists elevation rows from the top (+y) down; MuJoCo normalises them to [0, 1].
        values = " ".join(f"{v:.4f}" for v in (h[::-1] - h.min()).ravel())
        rx, ry = self.half_size_xy_m
        return (
            f'<hfield name="{GROUND_GEOM}" nrow="{h.shape[0]}" ncol="{h.shape[1]}" '
            f'size="{rx:.3f} {ry:.3f} {span:.4f} 1" elevation="{values}"/>'
        )

    def mjcf_geom(self, contype: int, conaffinity: int, friction: float) -> str:
        """The ground ``<geom>`` colliding with the given bit masks."""
        common = (
            f'name="{GROUND_GEOM}" contype="{contype}" conaffinity="{conaffinity}" friction="{friction} 0.005 0.0001"'
        )
        if self.is_flat:
            return f'<geom {common} type="plane" size="0 0 1" pos="0 0 {self.base_z_m:.4f}" material="road"/>'
        cx, cy = self.centre_xy_m
        return (
            f'<geom {common} type="hfield" hfield="{GROUND_GEOM}" '
            f'pos="{cx:.3f} {cy:.3f} {float(self.heights_m.min()):.4f}" material="road"/>'
        )


def ground_along_path(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, margin_m: float = 30.0, cell_m: float = 1.0, max_cells: int = 1_000_000
) -> Ground:
    """The ground under a path: flat if its heights span < FLAT_TOLERANCE_M, else a height field.

    The grid covers the path's bounding box plus ``margin_m``; its cells grow beyond ``cell_m``
    only as far as needed to stay under ``max_cells``.
    """
    z = np.asarray(z, float)
    if np.ptp(z) < FLAT_TOLERANCE_M:
        return Ground(base_z_m=float(np.median(z)))
    lo = np.array([x.min(), y.min()]) - margin_m
    hi = np.array([x.max(), y.max()]) + margin_m
    cell_m = max(cell_m, float(np.sqrt(np.prod(hi - lo) / max_cells)))
    ncol, nrow = (np.ceil((hi - lo) / cell_m).astype(int) + 1).tolist()
    gx = np.linspace(lo[0], hi[0], ncol)
    gy = np.linspace(lo[1], hi[1], nrow)
    grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    _, nearest = cKDTree(np.column_stack([x, y])).query(grid)
    return Ground(
        base_z_m=float(z[0]),
        heights_m=z[nearest].reshape(nrow, ncol),
        centre_xy_m=tuple(((lo + hi) / 2).tolist()),
        half_size_xy_m=tuple(((hi - lo) / 2).tolist()),
    )


def penetration_by_vehicle_m(data: mujoco.MjData, tyre_vehicle: np.ndarray, n_vehicles: int) -> np.ndarray:
    """Per vehicle, the deepest current penetration (m, >= 0) of its tyres into the ground.

    ``tyre_vehicle`` maps each geom id to its vehicle's index if it is a tyre, else to -1. Tyres
    touch nothing but the ground (collision bits), so every contact of a tyre is one with the ground.
    """
    deepest = np.zeros(n_vehicles + 1)  # the last entry collects the contacts of no tyre
    n = data.ncon
    if n:
        contact = data.contact
        np.maximum.at(deepest, tyre_vehicle[contact.geom[:n]].max(axis=1), -contact.dist[:n])
    return deepest[:n_vehicles]
