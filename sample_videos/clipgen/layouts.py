"""The two world layouts of the sample clips: an urban crossroads and a rural road."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from sample_videos.clipgen.geometry import Path, centreline, straight
from sample_videos.clipgen.world import (
    Geom,
    Material,
    Mesh,
    World,
    add_building,
    add_parked_car,
    add_pole,
    add_tree,
    stripe,
    yaw_quat,
)
from stages.simulate.presets import PRESETS

LANE_M = 3.5
LINE_M = 0.12
PARKED_PRESETS = ("sedan", "sedan", "sedan", "suv", "suv", "van")


def _common_materials(world: World, rng: np.random.Generator) -> None:
    world.texture("foliage", "foliage", rng, tile_m=3.0)
    world.colour("paint_line", (0.93, 0.93, 0.9, 1.0), specular=0.2)
    world.colour("metal", (0.45, 0.47, 0.5, 1.0), specular=0.5)


# ------------------------------------------------------------------------------------ crossroads


@dataclass(frozen=True)
class Crossroads:
    """A main road (two lanes, a parking lane each side) crossed by a two-lane street.

    Road-local coordinates: ``u`` along the main road from ``origin_xy`` at heading ``yaw_rad``,
    ``v`` to its left; the cross street is centred at ``u = cross_u_m``.
    """

    origin_xy: tuple[float, float]
    yaw_rad: float
    cross_u_m: float
    u_range_m: tuple[float, float]
    cross_v_range_m: tuple[float, float] = (-90.0, 90.0)
    parking_m: float = 2.3
    cross_half_m: float = 4.0
    sidewalk_m: float = 3.5

    @property
    def kerb_m(self) -> float:
        return LANE_M + self.parking_m

    def to_world(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(self.yaw_rad), np.sin(self.yaw_rad)
        return self.origin_xy[0] + c * np.asarray(u) - s * np.asarray(v), self.origin_xy[1] + s * np.asarray(u) + c * np.asarray(v)

    def main_centre(self) -> Path:
        """Centreline of the main road, driven towards +u."""
        lo, hi = self.u_range_m
        return centreline(self.to_world(lo, 0.0), self.yaw_rad, straight(hi - lo))

    def cross_centre(self) -> Path:
        """Centreline of the cross street, driven towards +v (to the main road's left)."""
        lo, hi = self.cross_v_range_m
        return centreline(self.to_world(self.cross_u_m, lo), self.yaw_rad + np.pi / 2, straight(hi - lo))

    def box(self, world: World, u0, u1, v0, v1, z0, z1, material: str) -> None:
        """A box given by its road-local extents."""
        x, y = self.to_world((u0 + u1) / 2, (v0 + v1) / 2)
        size = (abs(u1 - u0) / 2, abs(v1 - v0) / 2, (z1 - z0) / 2)
        world.geoms.append(Geom("box", (float(x), float(y), (z0 + z1) / 2), size, material, yaw_quat(self.yaw_rad)))

    def stripe(self, world: World, u0, v0, u1, v1, width_m=LINE_M) -> None:
        stripe(world, "paint_line", self.to_world(u0, v0), self.to_world(u1, v1), width_m)


def urban_world(rng: np.random.Generator, road: Crossroads) -> World:
    """Asphalt everywhere at street level; blocks are raised sidewalks carrying the buildings."""
    world = World(ground_material="asphalt")
    world.texture("asphalt", "asphalt", rng, tile_m=8.0)
    world.texture("paving", "paving", rng, tile_m=4.0)
    world.texture("kerb", "stone", rng, tile_m=1.5)
    _common_materials(world, rng)
    for u_side in (-1, 1):
        for v_side in (-1, 1):
            _block(world, rng, road, u_side, v_side)
    _main_markings(world, road)
    _cross_markings(world, road)
    _parked_cars(world, rng, road)
    _traffic_lights(world, road)
    _road_ends(world, rng, road)
    return world


def _block(world: World, rng, road: Crossroads, u_side: int, v_side: int) -> None:
    """One quadrant: sidewalk slab with kerbs, facades along both streets, trees, street lights."""
    depth_m = 70.0
    near_u = road.cross_u_m + u_side * road.cross_half_m
    far_u = road.u_range_m[1] + 10 if u_side > 0 else road.u_range_m[0] - 10
    near_v, far_v = v_side * road.kerb_m, v_side * (road.kerb_m + depth_m)
    road.box(world, near_u, far_u, near_v, far_v, 0.0, 0.14, "paving")
    road.box(world, near_u, far_u, near_v, near_v + v_side * 0.25, 0.0, 0.15, "kerb")
    road.box(world, near_u, near_u + u_side * 0.25, near_v, far_v, 0.0, 0.15, "kerb")
    front_v = v_side * (road.kerb_m + road.sidewalk_m)
    corner_u = near_u + u_side * road.sidewalk_m
    row_end_depth = 0.0
    u = corner_u
    while abs(u - corner_u) < abs(far_u - corner_u) - 8:
        width, depth, height = rng.uniform(7, 18), rng.uniform(10, 15), rng.uniform(7, 24)
        x, y = road.to_world(u + u_side * width / 2, front_v + v_side * depth / 2)
        add_building(world, rng, f"bld_{len(world.meshes)}", float(x), float(y), road.yaw_rad + (np.pi if v_side > 0 else 0.0), width, depth, height)
        row_end_depth = depth if u == corner_u else row_end_depth
        u += u_side * (width + rng.uniform(0.0, 1.5))
    v = front_v + v_side * (row_end_depth + 1.0)
    while abs(v) < depth_m - 5:
        width, depth, height = rng.uniform(7, 16), rng.uniform(10, 14), rng.uniform(7, 20)
        x, y = road.to_world(corner_u + u_side * depth / 2, v + v_side * width / 2)
        add_building(world, rng, f"bld_{len(world.meshes)}", float(x), float(y), road.yaw_rad + (np.pi / 2 if u_side > 0 else -np.pi / 2), width, depth, height)
        v += v_side * (width + rng.uniform(0.0, 1.5))
    tree_v = v_side * (road.kerb_m + 1.6)
    u = near_u + u_side * rng.uniform(6, 10)
    while abs(u - near_u) < abs(far_u - near_u) - 5:
        x, y = road.to_world(u, tree_v)
        add_tree(world, rng, float(x), float(y), ground_z=0.14)
        u += u_side * rng.uniform(12, 20)
    u = near_u + u_side * rng.uniform(14, 20)
    while abs(u - near_u) < abs(far_u - near_u) - 5:
        x, y = road.to_world(u, v_side * (road.kerb_m + 0.5))
        _street_light(world, f"light_{len(world.obstacles)}", float(x), float(y), road.yaw_rad + (np.pi / 2 if v_side < 0 else -np.pi / 2))
        u += u_side * rng.uniform(26, 34)


def _street_light(world: World, name: str, x: float, y: float, towards_road_yaw: float) -> None:
    add_pole(world, name, x, y, 7.0, 0.16, "metal")
    dx, dy = 0.9 * np.cos(towards_road_yaw), 0.9 * np.sin(towards_road_yaw)
    world.geoms.append(Geom("box", (x + dx, y + dy, 7.0), (0.9, 0.08, 0.05), "metal", yaw_quat(towards_road_yaw)))
    world.geoms.append(Geom("box", (x + 2 * dx, y + 2 * dy, 6.95), (0.35, 0.15, 0.06), "metal", yaw_quat(towards_road_yaw)))


def _main_markings(world: World, road: Crossroads) -> None:
    """Centre line (dashed, solid near the junction), parking lines, stop lines, crosswalks."""
    lo, hi = road.u_range_m
    junction = road.cross_u_m
    gap = road.cross_half_m + 4.0  # crosswalk and stop line sit between the junction and here
    for u_side in (-1, 1):
        start, end = junction + u_side * gap, (hi if u_side > 0 else lo)
        solid_end = start + u_side * 25.0
        road.stripe(world, start, 0.0, solid_end, 0.0)
        u = solid_end + u_side * 6.0
        while abs(u - start) < abs(end - start) - 3:
            road.stripe(world, u, 0.0, u + u_side * 3.0, 0.0)
            u += u_side * 9.0
        for v in (-LANE_M, LANE_M):
            road.stripe(world, start, v, end, v, 0.1)
        stop_u = junction + u_side * (gap - 0.3)
        lane_v = -LANE_M / 2 * u_side  # the lane that approaches the junction on this arm
        road.stripe(world, stop_u, lane_v - LANE_M / 2, stop_u, lane_v + LANE_M / 2, 0.4)
        _crosswalk(world, road, junction + u_side * (road.cross_half_m + 2.0), road.kerb_m, along_u=True)


def _crosswalk(world: World, road: Crossroads, at_m: float, half_span_m: float, along_u: bool) -> None:
    """Zebra stripes (0.5 m wide, 0.5 m apart, 3 m long) across a road at ``at_m``."""
    for offset in np.arange(-half_span_m + 0.5, half_span_m - 0.4, 1.0):
        if along_u:
            road.stripe(world, at_m - 1.5, offset, at_m + 1.5, offset, 0.5)
        else:
            road.stripe(world, road.cross_u_m + offset, at_m - 1.5, road.cross_u_m + offset, at_m + 1.5, 0.5)


def _cross_markings(world: World, road: Crossroads) -> None:
    lo, hi = road.cross_v_range_m
    junction_gap = road.kerb_m + 4.0
    for v_side in (-1, 1):
        start, end = v_side * junction_gap, (hi if v_side > 0 else lo)
        v = start
        while abs(v) < abs(end) - 3:
            road.stripe(world, road.cross_u_m, v, road.cross_u_m, v + v_side * 3.0)
            v += v_side * 9.0
        stop_v = v_side * (junction_gap - 0.3)
        lane_u = road.cross_u_m + LANE_M / 2 * v_side
        road.stripe(world, lane_u - LANE_M / 2, stop_v, lane_u + LANE_M / 2, stop_v, 0.4)
        _crosswalk(world, road, v_side * (road.kerb_m + 2.0), road.cross_half_m, along_u=False)


def _parked_cars(world: World, rng, road: Crossroads) -> None:
    """Cars along both parking lanes, with gaps, kept clear of the junction."""
    lo, hi = road.u_range_m
    for v_side in (-1, 1):
        heading = road.yaw_rad + (np.pi if v_side > 0 else 0.0)
        for u0, u1 in ((lo + 5, road.cross_u_m - 22), (road.cross_u_m + 22, hi - 5)):
            u = u0 + rng.uniform(0, 6)
            while u < u1 - 5:
                preset = PRESETS[PARKED_PRESETS[rng.integers(len(PARKED_PRESETS))]]
                if rng.random() < 0.7:
                    along = u + (preset.rear_overhang_m if v_side < 0 else preset.length_m - preset.rear_overhang_m)
                    x, y = road.to_world(along, v_side * (LANE_M + road.parking_m / 2))
                    add_parked_car(world, rng, f"parked_{len(world.obstacles)}", preset, float(x), float(y), heading)
                u += preset.length_m + rng.uniform(1.0, 3.5)


def _traffic_lights(world: World, road: Crossroads) -> None:
    """A signal on a pole at each corner, facing the traffic that approaches past it."""
    housing = world.colour("signal", (0.12, 0.12, 0.1, 1.0))
    lamps = (world.colour("lamp_red", (0.9, 0.1, 0.05, 1.0), 0.8), world.colour("lamp_amber", (0.5, 0.35, 0.05, 1.0)), world.colour("lamp_green", (0.05, 0.3, 0.1, 1.0)))
    for u_side, v_side in ((-1, -1), (1, 1), (-1, 1), (1, -1)):
        u = road.cross_u_m + u_side * (road.cross_half_m + 0.6)
        v = v_side * (road.kerb_m + 0.6)
        x, y = road.to_world(u, v)
        add_pole(world, f"signal_{len(world.obstacles)}", float(x), float(y), 3.6, 0.14, "metal")
        facing = road.yaw_rad + (np.pi if u_side < 0 else 0.0)
        fx, fy = np.cos(facing), np.sin(facing)
        world.geoms.append(Geom("box", (float(x), float(y), 3.95), (0.14, 0.16, 0.45), housing, yaw_quat(facing)))
        for i, lamp in enumerate(lamps):
            world.geoms.append(Geom("cylinder", (float(x + 0.15 * fx), float(y + 0.15 * fy), 4.25 - 0.3 * i), (0.1, 0.01), lamp, _facing_quat(facing)))


def _facing_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    """A disc (cylinder axis) pointing along heading ``yaw_rad`` in the ground plane."""
    q = (Rotation.from_euler("z", yaw_rad) * Rotation.from_euler("y", np.pi / 2)).as_quat()
    return (q[3], q[0], q[1], q[2])


def _road_ends(world: World, rng, road: Crossroads) -> None:
    """Rows of buildings closing the far ends of both streets, so the horizon has structure."""
    lo, hi = road.u_range_m
    for u in (lo - 20, hi + 20):
        v = -40.0
        while v < 40:
            width = rng.uniform(8, 16)
            x, y = road.to_world(u + (6 if u > hi else -6), v + width / 2)
            add_building(world, rng, f"bld_{len(world.meshes)}", float(x), float(y), road.yaw_rad + (np.pi / 2 if u > hi else -np.pi / 2), width, 12.0, rng.uniform(9, 26))
            v += width + rng.uniform(0, 1)


# ----------------------------------------------------------------------------------------- rural


def ribbon(path: Path, v_lo: float, v_hi: float, z_top: float, tile_m: float, step_m: float = 2.0) -> Mesh:
    """A thin slab along ``path`` between lateral offsets ``v_lo`` and ``v_hi`` (left positive),
    textured in world metres: u across, v along (tile ``tile_m``)."""
    s = np.arange(0.0, path.length_m, step_m)
    x, y, yaw = path.at(s)
    nx, ny = -np.sin(yaw), np.cos(yaw)
    verts, uvs = [], []
    for z in (z_top, z_top - 0.05):
        for v in (v_lo, v_hi):
            verts.append(np.column_stack([x + v * nx, y + v * ny, np.full_like(x, z)]))
            uvs.append(np.column_stack([np.full_like(s, v / tile_m), s / tile_m]))
    n = len(s)
    k = np.arange(n - 1)
    top = np.concatenate([np.column_stack([k, k + 1, n + k + 1]), np.column_stack([k, n + k + 1, n + k])])
    bottom = top[:, ::-1] + 2 * n
    return Mesh(np.concatenate(verts), np.concatenate([top, bottom]), np.concatenate(uvs))


def rural_world(rng: np.random.Generator, centre: Path, half_width_m: float = 2 * LANE_M) -> World:
    """A four-lane country road along ``centre``: asphalt ribbon with a double centre line,
    dashed lane lines and solid edge lines, meadows, tree clusters, houses, posts and hills."""
    world = World(ground_material="grass")
    world.texture("grass", "grass", rng, tile_m=6.0)
    world.texture("asphalt", "asphalt", rng, tile_m=8.0)
    world.materials["road"] = Material(texture="asphalt")
    world.texture("hill", "grass", rng, tile_m=60.0)
    _common_materials(world, rng)
    shoulder = half_width_m + 0.8
    world.meshes["road"] = ribbon(centre, -shoulder, shoulder, 0.01, 8.0)
    world.geoms.append(Geom("mesh", (0, 0, 0), (), "road", mesh="road"))
    for name, v_lo, v_hi in (("edge_l", half_width_m - 0.2, half_width_m), ("edge_r", -half_width_m, -half_width_m + 0.2), ("centre_l", 0.06, 0.18), ("centre_r", -0.18, -0.06)):
        world.meshes[name] = ribbon(centre, v_lo, v_hi, 0.014, 8.0)
        world.geoms.append(Geom("mesh", (0, 0, 0), (), "paint_line", mesh=name))
    for v in (-LANE_M, LANE_M):
        for s in np.arange(4.0, centre.length_m - 6.0, 13.5):
            a, b = _offset_points(centre, np.array([s, s + 4.5]), v)
            stripe(world, "paint_line", a, b, LINE_M, z=0.014)
    clear = cKDTree(np.column_stack([centre.x_m, centre.y_m])[::20])
    _roadside(world, rng, centre, clear, half_width_m)
    _hills(world, rng, centre)
    return world


def _offset_points(path: Path, s: np.ndarray, v: float) -> np.ndarray:
    x, y, yaw = path.at(s)
    return np.column_stack([x - v * np.sin(yaw), y + v * np.cos(yaw)])


def _roadside(world: World, rng, centre: Path, clear: cKDTree, half_width_m: float) -> None:
    """Delineator and power-line posts (obstacles), tree clusters, houses and a parked car."""
    white = world.colour("post_white", (0.92, 0.92, 0.9, 1.0))
    wood = world.colour("wood", (0.38, 0.3, 0.22, 1.0))
    for s in np.arange(10.0, centre.length_m - 5, 50.0):
        for v in (half_width_m + 1.6, -half_width_m - 1.6):
            (x, y), = _offset_points(centre, np.array([s]), v)
            add_pole(world, f"post_{len(world.obstacles)}", float(x), float(y), 1.0, 0.1, white)
    for s in np.arange(25.0, centre.length_m - 5, 45.0):
        (x, y), = _offset_points(centre, np.array([s]), half_width_m + 6.0)
        add_pole(world, f"power_pole_{len(world.obstacles)}", float(x), float(y), 9.0, 0.26, wood)
    for _ in range(140):
        s = rng.uniform(0, centre.length_m)
        v = rng.choice([-1, 1]) * rng.uniform(half_width_m + 6, 45)
        (cx, cy), = _offset_points(centre, np.array([s]), v)
        for _ in range(rng.integers(1, 6)):
            x, y = cx + rng.normal(0, 4), cy + rng.normal(0, 4)
            if clear.query([x, y])[0] > half_width_m + 4:
                add_tree(world, rng, float(x), float(y))
    for _ in range(9):
        s = rng.uniform(0, centre.length_m)
        side = rng.choice([-1, 1])
        (x, y), = _offset_points(centre, np.array([s]), side * rng.uniform(22, 70))
        width, depth = rng.uniform(8, 14), rng.uniform(7, 10)
        if clear.query([x, y])[0] > 12 + width / 2:
            _, _, yaw = centre.at(s)
            add_building(world, rng, f"bld_{len(world.meshes)}", float(x), float(y), float(yaw) + (np.pi if side > 0 else 0.0), width, depth, rng.uniform(5, 9))
    for s in (0.3 * centre.length_m, 0.75 * centre.length_m):
        _, _, yaw = centre.at(s)
        (x, y), = _offset_points(centre, np.array([s]), -half_width_m - 2.2)
        preset = PRESETS[PARKED_PRESETS[rng.integers(len(PARKED_PRESETS))]]
        add_parked_car(world, rng, f"parked_{len(world.obstacles)}", preset, float(x), float(y), float(yaw))


def _hills(world: World, rng, centre: Path) -> None:
    """Broad low hills far from the road: texture on the skyline."""
    mid_x, mid_y = centre.x_m.mean(), centre.y_m.mean()
    for bearing in np.linspace(0, 2 * np.pi, 9)[:-1] + rng.uniform(0, 0.6):
        dist = rng.uniform(450, 700)
        world.geoms.append(
            Geom("ellipsoid", (mid_x + dist * np.cos(bearing), mid_y + dist * np.sin(bearing), -20.0), (rng.uniform(150, 260), rng.uniform(150, 260), rng.uniform(45, 90)), "hill")
        )
