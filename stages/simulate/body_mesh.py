"""A car's visual body as a closed triangle mesh, with skinning weights for a three-part bumper
at each end (paper section 5).

The body is lofted along x: at each of ``sections`` stations a closed cross-section (a ring of
``ring`` vertices) in the y-z plane, and a flat cap (a fan to one vertex) closing each end. A
cross-section is the union of two convex shapes: the lower body, a full-width box with rounded
edges from the ground clearance to the belt line, its top crowned; and the greenhouse, a narrower
superellipse from just below the belt line up to the roof, whose sides lean in towards it. Less the
wheel arches: outboard of the wheel well's inner wall, below a circle round each axle. The union
less the arches is star-shaped about a point on the centre plane above the arches' tops, so its
boundary is one radius per direction from there: found by bisection along rays sampled densely
in angle, the two shapes' radii joined by a smooth maximum (a fillet at the shoulder), the arches'
cut by a smooth minimum; then resampled by arc length (separately below and above the rays'
origin) so the ring's vertices are evenly spread. Along x the belt line falls towards the nose
(the bonnet), the greenhouse rises from the belt line to the roof between the rear window's base
and the windscreen's, and the corners are rounded near each end, seen from above and from the
side. The greenhouse's length and shape follow from the preset's height: a sedan's between a
boot and a bonnet, a van's roof from the tail to a short bonnet, an SUV's between. Stations
cluster towards the ends, where the bumpers bend.

Everything is in the vehicle frame: the origin is the reference point (rear-axle centre on the
ground), x forward, y left, z up.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from stages.simulate.bumpers import PART_NAMES, part_centre_y_m
from stages.simulate.presets import VehiclePreset

BONES = ("chassis", *(part.removeprefix("bumper_") for part in PART_NAMES))
"""The skinning bones: the chassis and three bumper parts at each end (left is +y)."""
CRUSH_DEPTH_M = 0.6
"""Default depth of the crush zone at each end: vertices nearer the end than this follow the bumper."""

CLEARANCE_OF_WHEEL = 0.5
"""Ground clearance as a fraction of the wheel radius."""
BELT_OF_HEIGHT = 0.52
"""Belt line (top of the lower body) as a fraction of the height."""
GREENHOUSE_OF_WIDTH = (0.86, 0.95)
"""Greenhouse half-width over body half-width, sedan to van."""
GREENHOUSE_EXPONENT = (2.6, 4.5)
"""Superellipse exponent of the greenhouse, sedan (round) to van (boxy)."""
EDGE_RADIUS_M, SHOULDER_RADIUS_M = 0.10, 0.14
"""Radii rounding the lower body's bottom edges (sills) and top edges (shoulders)."""
CROWN_M = 0.04
"""How much higher the bonnet and boot lid are on the centre line than at their edges."""
ARCH_GAP_M = 0.07
"""Wheel arch radius beyond the wheel's."""
ARCH_WELL_INSET_M = 0.17
"""The wheel well's inner wall inboard of the wheel centre (half a tyre and steering room)."""
ARCH_LIP_M = 0.04
"""Width of the rounding on the wheel arch's edges."""
STATIONS = ((0.17, 0.34, 0.60, 0.78), (0.0, 0.05, 0.76, 0.85))
"""Along the body from the tail (0) to the nose (1), sedan and van: rear window base, roof start,
roof end, windscreen base."""
BONNET_DROP_OF_HEIGHT = (0.09, 0.05)
"""How far the belt line falls from the windscreen's base to the nose, over the height."""
CORNER_PLAN_M = 0.30
"""Radius rounding the body's corners seen from above."""
CORNER_SIDE_M = 0.12
"""Radius rounding the ends' top and bottom edges seen from the side."""
UNION_SMOOTHING_M = 0.06
"""Width of the fillet where greenhouse and lower body meet."""
SEDAN_HEIGHT_M, VAN_HEIGHT_M = 1.45, 2.20
"""Heights between which the body's proportions go from a sedan's to a van's."""


@dataclass(frozen=True, eq=False)
class BodyMesh:
    """A body mesh in the vehicle frame with its skinning weights (read-only arrays)."""

    vertices: np.ndarray
    """(V, 3) rest positions."""
    faces: np.ndarray
    """(F, 3) vertex indices, counter-clockwise seen from outside."""
    weights: np.ndarray
    """(V, len(BONES)) skinning weights, each row summing to 1."""
    bone_rest: np.ndarray
    """(len(BONES), 3) each bone's pivot at rest: the reference point for the chassis; for a bumper
    part the middle of its third of the body's end at bumper height (the wheel radius)."""
    crush_depth_m: float


@lru_cache(maxsize=32)
def car_mesh(
    preset: VehiclePreset, crush_depth_m: float = CRUSH_DEPTH_M, sections: int = 112, ring: int = 64
) -> BodyMesh:
    """The body of ``preset`` as a closed mesh of ``sections * ring + 2`` vertices, with weights.
    Made once per process and preset (0.25 s; its arrays are read-only, so it can be shared).

    It spans x from ``-rear_overhang_m`` to ``wheelbase_m + front_overhang_m``, y over
    ``width_m`` and z from ``CLEARANCE_OF_WHEEL * wheel_radius_m`` to ``height_m``.
    """
    if not 0 < crush_depth_m <= preset.length_m / 2:
        raise ValueError(f"crush_depth_m {crush_depth_m:g} must be in (0, half the length {preset.length_m / 2:g}] m")
    if sections < 8 or ring < 8 or ring % 2:
        raise ValueError(f"need sections >= 8 and an even ring >= 8 (got {sections}, {ring})")
    x = _stations_x(preset, sections)
    rings = _sections(preset, x, ring)  # (S, ring, 3)
    x_rear, x_front = x[0], x[-1]
    caps = np.array([[x_rear, 0.0, rings[0, :, 2].mean()], [x_front, 0.0, rings[-1, :, 2].mean()]])
    vertices = np.concatenate([rings.reshape(-1, 3), caps])
    faces = _loft_faces(sections, ring)
    return BodyMesh(
        _read_only(vertices),
        _read_only(faces),
        _read_only(bumper_weights(vertices, preset, crush_depth_m)),
        _read_only(bone_rest(preset)),
        float(crush_depth_m),
    )


def bone_rest(preset: VehiclePreset) -> np.ndarray:
    """(len(BONES), 3) rest pivots: the reference point, then the bumper parts at each end."""
    x_front, x_rear = preset.wheelbase_m + preset.front_overhang_m, -preset.rear_overhang_m
    z = preset.wheel_radius_m
    return np.array([[0.0, 0.0, 0.0]] + [[x_end, y, z] for x_end in (x_front, x_rear) for y in part_centre_y_m(preset)])


def bumper_weights(vertices: np.ndarray, preset: VehiclePreset, crush_depth_m: float = CRUSH_DEPTH_M) -> np.ndarray:
    """(V, len(BONES)) weights: a smoothstep in x from 0 at ``crush_depth_m`` inside an end to 1 at
    the end goes to that end's bumper, shared across y between its left, centre and right parts by
    Gaussians (sigma a sixth of the width) at their pivots, normalised; the rest is the chassis'."""
    x, y = vertices[:, 0], vertices[:, 1]
    x_front, x_rear = preset.wheelbase_m + preset.front_overhang_m, -preset.rear_overhang_m
    front = _smoothstep((x - (x_front - crush_depth_m)) / crush_depth_m)
    rear = _smoothstep(((x_rear + crush_depth_m) - x) / crush_depth_m)
    centres = part_centre_y_m(preset)  # left, centre, right
    sigma = preset.width_m / 6
    across = np.exp(-0.5 * ((y[:, None] - centres[None, :]) / sigma) ** 2)
    across /= across.sum(axis=1, keepdims=True)
    return np.column_stack([1.0 - front - rear, front[:, None] * across, rear[:, None] * across])


def _proportions(preset: VehiclePreset) -> float:
    """0 for a sedan's proportions, 1 for a van's, from the height (square root: an SUV's tailgate
    is nearly a van's, its bonnet still a car's)."""
    return float(np.sqrt(np.clip((preset.height_m - SEDAN_HEIGHT_M) / (VAN_HEIGHT_M - SEDAN_HEIGHT_M), 0.0, 1.0)))


def _stations_x(preset: VehiclePreset, sections: int) -> np.ndarray:
    """x of the sections, about four times denser at the ends than mid-body."""
    u = np.linspace(0.0, 1.0, sections)
    s = u - 0.6 * np.sin(2 * np.pi * u) / (2 * np.pi)
    return -preset.rear_overhang_m + preset.length_m * s


def _sections(preset: VehiclePreset, x: np.ndarray, ring: int) -> np.ndarray:
    """(S, ring, 3) the cross-section ring at each x: bottom centre, up the right side (-y) to the
    roof, down the left side."""
    mix = _proportions(preset)

    def lerp(pair: tuple[float, float]) -> float:
        return (1 - mix) * pair[0] + mix * pair[1]

    length, height, r_wheel = preset.length_m, preset.height_m, preset.wheel_radius_m
    s = (x + preset.rear_overhang_m) / length  # 0 at the tail, 1 at the nose
    end_m = np.minimum(s, 1 - s) * length  # distance to the nearer end
    half_w = preset.width_m / 2 - _corner(end_m, CORNER_PLAN_M)
    side = _corner(end_m, CORNER_SIDE_M)
    rear_base, roof_start, roof_end, screen_base = (lerp((a, b)) for a, b in zip(*STATIONS))

    bottom = CLEARANCE_OF_WHEEL * r_wheel + side
    bonnet = _smoothstep((s - screen_base) / (1 - screen_base))
    belt = (BELT_OF_HEIGHT - lerp(BONNET_DROP_OF_HEIGHT) * bonnet) * height - side
    cabin = _smoothstep((s - rear_base) / max(roof_start - rear_base, 1e-6))
    cabin = cabin * _smoothstep((screen_base - s) / (screen_base - roof_end))
    cabin_base = belt - 0.1
    cabin_up = 0.05 + (height - cabin_base - 0.05) * cabin
    cabin_half_w = lerp(GREENHOUSE_OF_WIDTH) * half_w
    arch_top = np.minimum(_arch_top(preset, x), belt - 0.08)
    centre = np.maximum((bottom + belt) / 2, arch_top + 0.03)[:, None]  # the rays' origin, above any arch

    def lower(u, z):
        return _inside_rounded_box(u, z, half_w[:, None], bottom[:, None], belt[:, None])

    def greenhouse(u, z):
        n = lerp(GREENHOUSE_EXPONENT)
        dz = z - cabin_base[:, None]
        b = np.where(dz > 0, cabin_up[:, None], cabin_base[:, None] - bottom[:, None] - 0.02)
        return np.abs(u / cabin_half_w[:, None]) ** n + np.abs(dz / b) ** n <= 1.0

    phi = np.linspace(-np.pi / 2, np.pi / 2, 8 * ring + 1)[None, :]  # bottom to roof on one side
    cos, sin = np.cos(phi), np.sin(phi)
    reach = float(np.hypot(preset.width_m, height)) + 1.0
    r_lower = _ray_exit(lower, centre, cos, sin, reach)
    r_cabin = _ray_exit(greenhouse, centre, cos, sin, reach)
    r = np.where(sin > 0, _smooth_max(r_lower, r_cabin, UNION_SMOOTHING_M), np.maximum(r_lower, r_cabin))
    # The wheel arch: the quadrant outboard of the wheel well's inner wall and below the arch's
    # top, which a ray enters once past both (rays start above the arch).
    well = preset.track_m / 2 - ARCH_WELL_INSET_M
    with np.errstate(divide="ignore", invalid="ignore"):
        enter = np.maximum(well / cos, (centre - arch_top[:, None]) / -sin)
    enter = np.where((sin < 0) & (cos > 1e-9) & np.isfinite(arch_top)[:, None], enter, np.inf)
    r = -_smooth_max(-r, -np.maximum(enter, 0.0), ARCH_LIP_M)
    u, z = r * cos, centre + r * sin  # (S, dense): distance from the centre plane, height

    half = ring // 2
    low = half * 7 // 16  # of a side's segments, those below the rays' origin
    mid = 4 * ring  # the horizontal ray
    u_low, z_low = _resample_by_length(u[:, : mid + 1], z[:, : mid + 1], low + 1)
    u_up, z_up = _resample_by_length(u[:, mid:], z[:, mid:], half - low + 1)
    u_even, z_even = np.concatenate([u_low, u_up[:, 1:]], axis=1), np.concatenate([z_low, z_up[:, 1:]], axis=1)
    y = np.concatenate([-u_even, u_even[:, half - 1 : 0 : -1]], axis=1)  # right side up, left side down
    z = np.concatenate([z_even, z_even[:, half - 1 : 0 : -1]], axis=1)
    return np.stack([np.broadcast_to(x[:, None], y.shape), y, z], axis=-1)


def _arch_top(preset: VehiclePreset, x: np.ndarray) -> np.ndarray:
    """Height of the wheel arches' top at each x (-inf away from the wheels): a circle
    ``ARCH_GAP_M`` wider than the wheel round each axle."""
    radius = preset.wheel_radius_m + ARCH_GAP_M
    top = np.full_like(x, -np.inf)
    for axle in (0.0, preset.wheelbase_m):
        dx = x - axle
        over = np.abs(dx) < radius
        top[over] = np.maximum(top[over], preset.wheel_radius_m + np.sqrt(radius**2 - dx[over] ** 2))
    return top


def _inside_rounded_box(u, z, half_w, bottom, top):
    """Whether (u, z) is inside the box |u| <= half_w, bottom <= z <= top with rounded edges
    (``EDGE_RADIUS_M`` below, ``SHOULDER_RADIUS_M`` above) and its top ``CROWN_M`` lower at the sides."""
    mid, half_h = (bottom + top) / 2, (top - bottom) / 2
    z = np.where(z > mid, z + CROWN_M * (u / half_w) ** 2, z)
    rho = np.where(z > mid, SHOULDER_RADIUS_M, EDGE_RADIUS_M)
    qu = np.abs(u) - half_w + rho
    qz = np.abs(z - mid) - half_h + rho
    outside = np.hypot(np.maximum(qu, 0.0), np.maximum(qz, 0.0)) + np.minimum(np.maximum(qu, qz), 0.0)
    return outside <= rho


def _ray_exit(inside, centre, cos, sin, reach: float, steps: int = 20) -> np.ndarray:
    """Distance along each ray from (0, centre) in direction (cos, sin) at which the convex region
    ``inside(u, z)`` ends, by bisection; 0 where the ray's origin is outside it. Twenty halvings
    of a reach of ~3 m place it within 3 micrometres."""
    shape = np.broadcast_shapes(centre.shape, cos.shape)
    lo, hi = np.zeros(shape), np.full(shape, reach)
    for _ in range(steps):
        t = (lo + hi) / 2
        ins = inside(t * cos, centre + t * sin)
        lo, hi = np.where(ins, t, lo), np.where(ins, hi, t)
    return np.where(inside(0 * cos, centre + 0 * sin), lo, 0.0)


def _smooth_max(a, b, k):
    """max(a, b), rounded where they are within ``k`` of each other (polynomial smooth maximum)."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.maximum(a, b) + h * h * k / 4


def _resample_by_length(u: np.ndarray, z: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each row's polyline (u, z) resampled at ``n`` points evenly spaced along its length, ends kept."""
    step = np.hypot(np.diff(u, axis=1), np.diff(z, axis=1))
    along = np.concatenate([np.zeros((len(u), 1)), np.cumsum(step, axis=1)], axis=1)
    target = np.linspace(0.0, 1.0, n)[None, :] * along[:, -1:]
    rows = [(np.interp(t, a, uu), np.interp(t, a, zz)) for t, a, uu, zz in zip(target, along, u, z)]  # per section
    return np.array([r[0] for r in rows]), np.array([r[1] for r in rows])


def _corner(end_m: np.ndarray, radius_m: float) -> np.ndarray:
    """How far a quarter circle of ``radius_m`` sets the surface in at ``end_m`` from the end."""
    d = np.clip(1 - end_m / radius_m, 0.0, 1.0)
    return radius_m * (1 - np.sqrt(1 - d * d))


def _smoothstep(t: np.ndarray) -> np.ndarray:
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _loft_faces(sections: int, ring: int) -> np.ndarray:
    """Two triangles per quad between neighbouring rings and a fan on each end ring to its cap
    vertex (the last two vertices), oriented outwards."""
    i, j = np.meshgrid(np.arange(sections - 1), np.arange(ring), indexing="ij")
    a = i * ring + j
    b = i * ring + (j + 1) % ring
    c, d = b + ring, a + ring
    sides = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    rear_cap, front_cap = sections * ring, sections * ring + 1
    j = np.arange(ring)
    last = (sections - 1) * ring
    rear = np.column_stack([np.full(ring, rear_cap), j, (j + 1) % ring])
    front = np.column_stack([np.full(ring, front_cap), last + (j + 1) % ring, last + j])
    return np.concatenate([sides, rear, front]).astype(np.int64)


def _read_only(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a
