"""Collisions between vehicle shells: overlap tests, the first contact, and a kinematic impact.

A shell is the preset's length x width box in plan view, spanning ``-rear_overhang_m`` to
``length_m - rear_overhang_m`` along the vehicle's x axis from the reference point (presets.py).
On flat ground two shells touch exactly when their rectangles overlap.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.integrate import cumulative_trapezoid

from sample_videos.clipgen.motion import Track
from stages.simulate.presets import VehiclePreset

CONTACT_TOLERANCE_S = 1e-5
"""Bisection stops when the first-contact bracket is this narrow."""

SIDES = ("front", "rear", "left", "right")
SIDE_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
"""Outward face normals in the vehicle frame, in the order of SIDES."""


@dataclass(frozen=True)
class Shell:
    """A vehicle's plan-view box at some instants: centre, heading and half extents."""

    cx: np.ndarray
    cy: np.ndarray
    yaw: np.ndarray
    half_length_m: float
    half_width_m: float

    @classmethod
    def of(cls, track: Track, preset: VehiclePreset, t_s) -> "Shell":
        x, y, yaw = track.at(t_s)
        offset = preset.body_centre_x_m
        return cls(x + offset * np.cos(yaw), y + offset * np.sin(yaw), yaw, preset.length_m / 2, preset.width_m / 2)

    def axes(self) -> np.ndarray:
        """Unit x and y axes of the box, shape (..., 2, 2): [axis, component]."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.stack([np.stack([c, s], -1), np.stack([-s, c], -1)], -2)

    def radius_along(self, directions: np.ndarray) -> np.ndarray:
        """Half the box's extent projected on each unit direction of ``directions`` (..., k, 2)."""
        ax = self.axes()[..., None, :, :]
        return self.half_length_m * np.abs(np.sum(ax[..., 0, :] * directions, -1)) + self.half_width_m * np.abs(
            np.sum(ax[..., 1, :] * directions, -1)
        )


def penetration(a: Shell, b: Shell) -> tuple[np.ndarray, np.ndarray]:
    """Separating-axis test: the smallest overlap over the four box axes (> 0 when the shells
    overlap, else minus a lower bound of the gap) and that axis, oriented from ``a`` to ``b``."""
    centre_gap = np.stack([b.cx - a.cx, b.cy - a.cy], -1)
    candidates = np.concatenate([a.axes(), b.axes()], -2)  # (..., 4, 2)
    along = np.sum(candidates * centre_gap[..., None, :], -1)
    overlap = a.radius_along(candidates) + b.radius_along(candidates) - np.abs(along)
    best = np.argmin(overlap, -1)
    depth = np.take_along_axis(overlap, best[..., None], -1)[..., 0]
    axis = np.take_along_axis(candidates, best[..., None, None], -2)[..., 0, :]
    sign = np.sign(np.take_along_axis(along, best[..., None], -1))
    return depth, axis * np.where(sign == 0, 1.0, sign)


def first_contact_s(track_a: Track, preset_a: VehiclePreset, track_b: Track, preset_b: VehiclePreset) -> float | None:
    """The first instant the two shells touch, to :data:`CONTACT_TOLERANCE_S`; None if never."""
    t = track_a.t_s
    depth, _ = penetration(Shell.of(track_a, preset_a, t), Shell.of(track_b, preset_b, t))
    touching = np.flatnonzero(depth > 0)
    if touching.size == 0:
        return None
    if touching[0] == 0:
        raise ValueError("the vehicles overlap from the first sample")
    lo, hi = t[touching[0] - 1], t[touching[0]]
    while hi - lo > CONTACT_TOLERANCE_S:
        mid = (lo + hi) / 2
        d, _ = penetration(Shell.of(track_a, preset_a, mid), Shell.of(track_b, preset_b, mid))
        lo, hi = (lo, mid) if d > 0 else (mid, hi)
    return float(hi)


def struck_sides(a: Shell, b: Shell) -> tuple[str, str]:
    """The side of each shell that faces the other along the contact normal (single instant)."""
    _, normal = penetration(a, b)
    sides = []
    for shell, towards in ((a, normal), (b, -normal)):
        c, s = np.cos(shell.yaw), np.sin(shell.yaw)
        local = np.array([c * towards[0] + s * towards[1], -s * towards[0] + c * towards[1]])
        sides.append(SIDES[int(np.argmax(SIDE_NORMALS @ local))])
    return sides[0], sides[1]


@dataclass(frozen=True)
class Impact:
    """A point-mass impulse model of the crash: plastic along the contact normal (small
    restitution), Coulomb friction across it, delivered over ``duration_s``; afterwards both cars
    skid to rest at ``skid_decel_m_s2`` with their bodies' heading frozen."""

    restitution: float = 0.1
    friction: float = 0.4
    duration_s: float = 0.12
    skid_decel_m_s2: float = 6.0


def velocity_changes(va, vb, normal, mass_a_kg, mass_b_kg, impact: Impact) -> tuple[np.ndarray, np.ndarray]:
    """Velocity change of each car for the impulse along ``normal`` (unit, from a to b)."""
    reduced_kg = mass_a_kg * mass_b_kg / (mass_a_kg + mass_b_kg)
    relative = va - vb
    closing = float(relative @ normal)
    j_normal = reduced_kg * (1 + impact.restitution) * max(closing, 0.0)
    sliding = relative - closing * normal
    sliding_m_s = float(np.hypot(*sliding))
    j_slide = min(reduced_kg * sliding_m_s, impact.friction * j_normal)
    impulse = j_normal * normal + (j_slide * sliding / sliding_m_s if sliding_m_s > 1e-9 else 0.0)
    return -impulse / mass_a_kg, impulse / mass_b_kg


def after_impact(track: Track, contact_s: float, dv: np.ndarray, impact: Impact) -> Track:
    """The track up to ``contact_s`` followed by the post-impact slide with velocity change ``dv``."""
    t = track.t_s
    hit = int(np.searchsorted(t, contact_s))
    v0 = np.array([track.vx_m_s[hit], track.vy_m_s[hit]])
    tau = np.clip((t[hit:] - contact_s) / impact.duration_s, 0.0, 1.0)
    blend = tau**2 * (3 - 2 * tau)
    v = v0 + blend[:, None] * dv
    released_m_s = max(float(np.hypot(*(v0 + dv))), 1e-6)
    skid_s = np.maximum(t[hit:] - contact_s - impact.duration_s, 0.0)
    v *= np.clip(1 - impact.skid_decel_m_s2 * skid_s / released_m_s, 0.0, 1.0)[:, None]
    x = track.x_m.copy()
    y = track.y_m.copy()
    vx, vy = track.vx_m_s.copy(), track.vy_m_s.copy()
    x[hit:] = x[hit] + cumulative_trapezoid(v[:, 0], t[hit:], initial=0.0)
    y[hit:] = y[hit] + cumulative_trapezoid(v[:, 1], t[hit:], initial=0.0)
    vx[hit:], vy[hit:] = v[:, 0], v[:, 1]
    yaw = track.yaw_rad.copy()
    yaw[hit:] = yaw[hit]
    return replace(track, x_m=x, y_m=y, yaw_rad=yaw, vx_m_s=vx, vy_m_s=vy)


@dataclass(frozen=True)
class Crash:
    """The facts of a collision that crash.json records."""

    first_contact_t_s: float
    vehicles: tuple[str, str]
    sides: dict[str, str]


SIDE_PROBE_S = 2e-3
"""The struck sides are read this long after first contact, when the overlap is a sliver."""


def collide(
    names: tuple[str, str],
    tracks: tuple[Track, Track],
    presets: tuple[VehiclePreset, VehiclePreset],
    impact: Impact = Impact(),
) -> tuple[Crash, Track, Track]:
    """Find the first contact of two scripted tracks and replace what follows by the impact slide."""
    (track_a, track_b), (preset_a, preset_b) = tracks, presets
    contact_s = first_contact_s(track_a, preset_a, track_b, preset_b)
    if contact_s is None:
        raise ValueError(f"scripted crash of {names} never happens")
    probe = contact_s + SIDE_PROBE_S
    sides = struck_sides(Shell.of(track_a, preset_a, probe), Shell.of(track_b, preset_b, probe))
    _, normal = penetration(Shell.of(track_a, preset_a, probe), Shell.of(track_b, preset_b, probe))
    velocity = [np.array([np.interp(contact_s, tr.t_s, tr.vx_m_s), np.interp(contact_s, tr.t_s, tr.vy_m_s)]) for tr in tracks]
    dv_a, dv_b = velocity_changes(*velocity, normal, preset_a.mass_kg, preset_b.mass_kg, impact)
    crash = Crash(contact_s, names, dict(zip(names, sides)))
    return crash, after_impact(track_a, contact_s, dv_a, impact), after_impact(track_b, contact_s, dv_b, impact)
