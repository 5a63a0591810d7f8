"""Curvature-continuous planar paths: centrelines built from straights, clothoids and arcs, and
lanes offset from them (including smooth lane changes)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import cumulative_trapezoid

PATH_STEP_M = 0.05
"""Arc-length step of the dense path samples (chord error of an R = 20 m arc is 0.02 mm)."""


@dataclass(frozen=True)
class Path:
    """A densely sampled planar path: arc length, position, heading (unwrapped) and curvature."""

    s_m: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    curvature_1_m: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def at(self, s_m) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position and heading at arc lengths ``s_m`` (linear interpolation of the dense samples)."""
        s_m = np.asarray(s_m, dtype=float)
        if np.any(s_m < -1e-9) or np.any(s_m > self.length_m + 1e-9):
            raise ValueError(f"arc length outside the path [0, {self.length_m:.1f}] m")
        return (
            np.interp(s_m, self.s_m, self.x_m),
            np.interp(s_m, self.s_m, self.y_m),
            np.interp(s_m, self.s_m, self.yaw_rad),
        )

    def reversed(self) -> "Path":
        """The same path driven the other way (for oncoming traffic)."""
        return Path(
            self.length_m - self.s_m[::-1],
            self.x_m[::-1],
            self.y_m[::-1],
            self.yaw_rad[::-1] + np.pi,
            -self.curvature_1_m[::-1],
        )


def straight(length_m: float) -> list[tuple[float, float]]:
    """Pieces of a straight (curvature stays zero)."""
    return [(length_m, 0.0)]


def turn(angle_rad: float, radius_m: float, clothoid_m: float) -> list[tuple[float, float]]:
    """Pieces of a curve: clothoid into an arc of ``radius_m``, the arc, clothoid out.

    Positive angles turn left. The two clothoids each turn ``clothoid_m / (2 radius_m)``.
    """
    curvature = np.sign(angle_rad) / radius_m
    arc_m = abs(angle_rad) * radius_m - clothoid_m
    if arc_m < 0:
        raise ValueError("clothoids longer than the whole turn")
    return [(clothoid_m, curvature), (arc_m, curvature), (clothoid_m, 0.0)]


def centreline(start_xy: tuple[float, float], start_yaw_rad: float, pieces: list[tuple[float, float]]) -> Path:
    """A path from ``pieces`` of (length_m, end curvature); curvature is linear in arc length
    within a piece, so it is continuous everywhere (straights, clothoids and arcs)."""
    lengths = np.array([p[0] for p in pieces])
    knots_s = np.concatenate([[0.0], np.cumsum(lengths)])
    knots_k = np.concatenate([[0.0], [p[1] for p in pieces]])
    n = int(np.ceil(knots_s[-1] / PATH_STEP_M)) + 1
    s = np.linspace(0.0, knots_s[-1], n)
    kappa = np.interp(s, knots_s, knots_k)
    yaw = start_yaw_rad + cumulative_trapezoid(kappa, s, initial=0.0)
    x = start_xy[0] + cumulative_trapezoid(np.cos(yaw), s, initial=0.0)
    y = start_xy[1] + cumulative_trapezoid(np.sin(yaw), s, initial=0.0)
    return Path(s, x, y, yaw, kappa)


@dataclass(frozen=True)
class LaneChange:
    """A lateral move from ``from_m`` to ``to_m`` (left of the centreline positive) that starts at
    centreline arc length ``start_m`` and takes ``length_m``; a quintic smoothstep, so the offset's
    first and second derivatives (heading and curvature) stay continuous."""

    start_m: float
    length_m: float
    from_m: float
    to_m: float

    def offset(self, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Lateral offset and its derivative along the centreline."""
        u = np.clip((s_m - self.start_m) / self.length_m, 0.0, 1.0)
        delta = self.to_m - self.from_m
        d = self.from_m + delta * (10 * u**3 - 15 * u**4 + 6 * u**5)
        dd = delta * 30 * u**2 * (1 - u) ** 2 / self.length_m
        return d, dd


def lane(centre: Path, offset_m: float, changes: tuple[LaneChange, ...] = ()) -> Path:
    """The path at ``offset_m`` left of ``centre`` (negative: right), with optional lane changes.

    Each change must start at the offset where the previous one ended.
    """
    s = centre.s_m
    d = np.full_like(s, offset_m)
    dd = np.zeros_like(s)
    current = offset_m
    for change in changes:
        if not np.isclose(change.from_m, current):
            raise ValueError("lane change starts away from the current offset")
        d_c, dd_c = change.offset(s)
        active = s >= change.start_m
        d[active], dd[active] = d_c[active], dd_c[active]
        current = change.to_m
    yaw_c = centre.yaw_rad
    x = centre.x_m - d * np.sin(yaw_c)
    y = centre.y_m + d * np.cos(yaw_c)
    along = 1.0 - centre.curvature_1_m * d
    yaw = yaw_c + np.arctan2(dd, along)
    arc = cumulative_trapezoid(np.hypot(along, dd), s, initial=0.0)
    curvature = np.gradient(yaw, arc)
    return Path(arc, x, y, yaw, curvature)
