"""The road surface under a trajectory, and how deep the tyres sink into it (paper section 4.4).

A trajectory's ``z`` is the road height under its reference point (the rear-axle centre on the
ground). Where it is flat the ground is a plane; where it climbs and falls the ground is a MuJoCo
height field over the path's bounding box whose every cell takes the height of the nearest path
sample, so the road is level across its width and follows the input along it: gravity then acts
on the simulated car as on the real road.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial import cKDTree

from stages.scene import ObstacleSpec
from stages.simulate.compiled import compiled
from stages.trajectory import Trajectory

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

    def height_at(self, x, y) -> np.ndarray:
        """The ground's height under points (m): the plane's, or the height field's (bilinear, as
        MuJoCo's triangles between cells; held at the border beyond the grid)."""
        x, y = np.asarray(x, float), np.asarray(y, float)
        if self.is_flat:
            return np.full(np.shape(x), self.base_z_m)
        rows, cols = self.heights_m.shape
        lo, hi = np.subtract(self.centre_xy_m, self.half_size_xy_m), np.add(self.centre_xy_m, self.half_size_xy_m)
        grid = RegularGridInterpolator((np.linspace(lo[1], hi[1], rows), np.linspace(lo[0], hi[0], cols)), self.heights_m)
        return grid(np.stack([np.clip(y, lo[1], hi[1]), np.clip(x, lo[0], hi[0])], axis=-1)).reshape(np.shape(x))

    @cached_property
    def mjcf_asset(self) -> str:
        """The ``<hfield>`` asset element (empty for a plane). Kept: a scene's worlds (the scene's,
        each vehicle's alone for the optimiser) share the ground, and the text of a grid of 280 000
        cells takes 0.06 s (0.15 s formatted value by value)."""
        if self.is_flat:
            return ""
        h = self.heights_m
        span = max(float(h.max() - h.min()), 1e-6)
        # MJCF lists elevation rows from the top (+y) down; MuJoCo normalises them to [0, 1].
        values = " ".join(["%.4f"] * h.size) % tuple((h[::-1] - h.min()).ravel().tolist())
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
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    margin_m: float = 30.0,
    cell_m: float = 1.0,
    max_cells: int = 1_000_000,
    cover_xy: np.ndarray | None = None,
) -> Ground:
    """The ground under a path: flat if its heights span < FLAT_TOLERANCE_M, else a height field.

    The grid covers the bounding box of the path and of the points ``cover_xy`` (N, 2) plus
    ``margin_m``; its cells grow beyond ``cell_m`` only as far as needed to stay under ``max_cells``.
    """
    z = np.asarray(z, float)
    if np.ptp(z) < FLAT_TOLERANCE_M:
        return Ground(base_z_m=float(np.median(z)))
    points = np.column_stack([x, y])
    covered = points if cover_xy is None else np.concatenate([points, np.reshape(cover_xy, (-1, 2))])
    lo, hi = covered.min(axis=0) - margin_m, covered.max(axis=0) + margin_m
    cell_m = max(cell_m, float(np.sqrt(np.prod(hi - lo) / max_cells)))
    ncol, nrow = (np.ceil((hi - lo) / cell_m).astype(int) + 1).tolist()
    gx = np.linspace(lo[0], hi[0], ncol)
    gy = np.linspace(lo[1], hi[1], nrow)
    grid = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    _, nearest = cKDTree(points).query(grid)
    return Ground(
        base_z_m=float(z[0]),
        heights_m=z[nearest].reshape(nrow, ncol),
        centre_xy_m=tuple(((lo + hi) / 2).tolist()),
        half_size_xy_m=tuple(((hi - lo) / 2).tolist()),
    )


def scene_ground(paths: Sequence[Trajectory], obstacles: Sequence[ObstacleSpec] = ()) -> Ground:
    """The ground of a scene: the first path's heights (the ego's, measured) under every path and obstacle.

    The other vehicles' files and the obstacles seldom give heights in the ego's frame (a GPS's
    altitude is metres off; a survey has its own datum), and mixed heights raise ridges where
    paths cross, so only the first path shapes the road and the rest stand on it (:func:`on_ground`).
    """
    cover = [np.column_stack([p.x, p.y]) for p in paths[1:]] + [np.array([o.position[:2] for o in obstacles]).reshape(-1, 2)]
    first = paths[0]
    return ground_along_path(first.x, first.y, first.z, cover_xy=np.concatenate(cover) if cover else None)


def on_ground(ground: Ground, path: Trajectory) -> Trajectory:
    """``path`` with its heights those of ``ground`` under it."""
    return replace(path, z=ground.height_at(path.x, path.y))


def obstacle_on_ground(ground: Ground, obstacle: ObstacleSpec) -> ObstacleSpec:
    """``obstacle`` with its base on ``ground`` (DESIGN.md: obstacles stand on the ground)."""
    x, y, _ = obstacle.position
    return replace(obstacle, position=(x, y, float(ground.height_at(x, y))))


@compiled
def deepest_tyre_contacts_m(contact_geom, contact_dist, tyre_vehicle, n_vehicles):
    """Per vehicle, the deepest current penetration (m, >= 0) of its tyres into the ground, from
    the contacts' geom pairs and distances (``mjData.contact``'s ``geom`` and ``dist``).

    ``tyre_vehicle`` maps each geom id to its vehicle's index if it is a tyre, else to -1. Tyres
    touch nothing but the ground (collision bits), so every contact of a tyre is one with the ground.
    """
    deepest = np.zeros(n_vehicles + 1)  # the last entry collects the contacts of no tyre
    for geoms, dist in zip(contact_geom, contact_dist):
        vehicle = max(tyre_vehicle[geoms[0]], tyre_vehicle[geoms[1]])
        deepest[vehicle] = np.maximum(deepest[vehicle], -dist)
    return deepest[:n_vehicles]
