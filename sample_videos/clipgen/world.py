"""The static world of a clip as plain data (geoms, meshes, materials, texture recipes), laid out
deterministically from a seed; the renderer turns it into MJCF. Also the scene's obstacle list.

Two layouts: an urban crossroads (main road with parking lanes, sidewalks, facades, trees,
street lights, traffic lights) and a rural road (carriageway ribbon along a curvy centreline,
meadows, trees, houses, posts, distant hills).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from sample_videos.clipgen.textures import car_paint
from stages.simulate.presets import VehiclePreset

MARK_Z = 0.004
"""Half-height of paint markings (thin boxes lying on the road)."""


@dataclass(frozen=True)
class Material:
    texture: str | None = None
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    tile_m: float | None = None
    """The texture repeats every ``tile_m`` metres in world units (texuniform); None: once per face."""
    specular: float = 0.1


@dataclass(frozen=True)
class Geom:
    kind: str
    """MuJoCo geom type: box, cylinder, ellipsoid or mesh."""
    pos: tuple[float, float, float]
    size: tuple[float, ...]
    """MuJoCo half sizes (box: 3; cylinder: radius, half height; ellipsoid: 3 radii)."""
    material: str
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    mesh: str | None = None


@dataclass(frozen=True)
class Mesh:
    vertices: np.ndarray
    faces: np.ndarray
    texcoords: np.ndarray


@dataclass
class World:
    """Everything static in a clip; ``textures`` maps a name to a recipe (function, seed, kwargs)."""

    ground_material: str
    textures: dict[str, tuple[str, int, dict]] = field(default_factory=dict)
    materials: dict[str, Material] = field(default_factory=dict)
    meshes: dict[str, Mesh] = field(default_factory=dict)
    geoms: list[Geom] = field(default_factory=list)
    obstacles: list[dict] = field(default_factory=list)

    def texture(self, name: str, recipe: str, rng: np.random.Generator, tile_m: float | None = None, **kwargs) -> str:
        """Register a procedural texture and a material using it; returns the material name."""
        self.textures[name] = (recipe, int(rng.integers(2**31)), kwargs)
        self.materials[name] = Material(texture=name, tile_m=tile_m)
        return name

    def colour(self, name: str, rgba, specular: float = 0.1) -> str:
        self.materials.setdefault(name, Material(rgba=tuple(rgba), specular=specular))
        return name


def yaw_quat(yaw_rad: float) -> tuple[float, float, float, float]:
    return (float(np.cos(yaw_rad / 2)), 0.0, 0.0, float(np.sin(yaw_rad / 2)))


def place(geoms: list[Geom], x: float, y: float, yaw_rad: float) -> list[Geom]:
    """Geoms given in a local frame, moved to the pose (x, y, yaw) in the world."""
    turn = Rotation.from_euler("z", yaw_rad)
    out = []
    for g in geoms:
        px, py, pz = turn.apply(g.pos)
        w, qx, qy, qz = g.quat
        q = (turn * Rotation.from_quat([qx, qy, qz, w])).as_quat()
        out.append(Geom(g.kind, (x + px, y + py, pz), g.size, g.material, (q[3], q[0], q[1], q[2]), g.mesh))
    return out


WHEEL_QUAT = (float(np.cos(np.pi / 4)), float(np.sin(np.pi / 4)), 0.0, 0.0)
"""Cylinder axis (z) turned onto the vehicle's y axis."""


def vehicle_geoms(world: World, preset: VehiclePreset, paint: str) -> list[Geom]:
    """A box-shaped car in its own frame (reference point: rear-axle centre on the ground):
    lower body, glass cabin with a roof, wheels, head and tail lights, number plates."""
    L, W, H = preset.length_m, preset.width_m, preset.height_m
    xc, r = preset.body_centre_x_m, preset.wheel_radius_m
    waist = 0.2 + 0.48 * (H - 0.2)
    glass = world.colour("glass", (0.08, 0.1, 0.13, 1.0), specular=0.6)
    tyre = world.colour("tyre", (0.05, 0.05, 0.05, 1.0))
    cabin_len = L * (0.52 if preset.name != "van" else 0.78)
    cabin_x = xc - 0.08 * L if preset.name != "van" else xc - 0.08
    shadow = world.colour("blob_shadow", (0.0, 0.0, 0.0, 0.45))
    geoms = [
        Geom("box", (xc, 0, 0.012), (L / 2 + 0.15, W / 2 + 0.12, 0.002), shadow),
        Geom("box", (xc, 0, (0.2 + waist) / 2), (L / 2, W / 2, (waist - 0.2) / 2), paint),
        Geom("box", (cabin_x, 0, (waist + H - 0.04) / 2), (cabin_len / 2, W * 0.44, (H - 0.04 - waist) / 2), glass),
        Geom("box", (cabin_x, 0, H - 0.02), (cabin_len / 2 - 0.1, W * 0.42, 0.02), paint),
    ]
    for axle_x in (0.0, preset.wheelbase_m):
        for side in (-1, 1):
            geoms.append(Geom("cylinder", (axle_x, side * (preset.track_m / 2), r), (r, 0.11), tyre, WHEEL_QUAT))
    front, rear = L - preset.rear_overhang_m, -preset.rear_overhang_m
    lamp_z = waist - 0.1
    head = world.colour("headlight", (0.95, 0.95, 0.85, 1.0), specular=0.8)
    tail = world.colour("taillight", (0.7, 0.05, 0.04, 1.0), specular=0.5)
    plate = world.colour("plate", (0.9, 0.9, 0.85, 1.0))
    for side in (-1, 1):
        geoms.append(Geom("box", (front + 0.01, side * (W / 2 - 0.22), lamp_z), (0.02, 0.18, 0.06), head))
        geoms.append(Geom("box", (rear - 0.01, side * (W / 2 - 0.2), lamp_z), (0.02, 0.16, 0.07), tail))
    for x_end in (front + 0.015, rear - 0.015):
        geoms.append(Geom("box", (x_end, 0, 0.42), (0.01, 0.26, 0.06), plate))
    return geoms


def paint_material(world: World, rng: np.random.Generator, name: str) -> str:
    return world.colour(name, (*car_paint(rng), 1.0), specular=0.5)


def building_mesh(width_m: float, depth_m: float, height_m: float) -> Mesh:
    """Four walls of a box building (base centre at the origin, front facing -y), each face with
    its own vertices so the facade texture spans it once."""
    hw, hd = width_m / 2, depth_m / 2
    corners = [(-hw, -hd), (hw, -hd), (hw, hd), (-hw, hd)]
    verts, uvs, faces = [], [], []
    for i in range(4):
        (x0, y0), (x1, y1) = corners[i], corners[(i + 1) % 4]
        base = len(verts)
        verts += [(x0, y0, 0), (x1, y1, 0), (x1, y1, height_m), (x0, y0, height_m)]
        uvs += [(0, 1), (1, 1), (1, 0), (0, 0)]
        faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return Mesh(np.array(verts, float), np.array(faces, int), np.array(uvs, float))


def add_building(world: World, rng: np.random.Generator, name: str, x, y, yaw_rad, width_m, depth_m, height_m) -> None:
    """A building with its own facade texture and a flat roof."""
    world.meshes[name] = building_mesh(width_m, depth_m, height_m)
    material = world.texture(name, "facade", rng, width_m=width_m, height_m=height_m)
    roof = world.colour("roof", (0.3, 0.29, 0.28, 1.0))
    local = [
        Geom("mesh", (0, 0, 0), (), material, mesh=name),
        Geom("box", (0, 0, height_m + 0.15), (width_m / 2 + 0.1, depth_m / 2 + 0.1, 0.15), roof),
    ]
    world.geoms += place(local, x, y, yaw_rad)


def add_tree(world: World, rng: np.random.Generator, x: float, y: float, ground_z: float = 0.0) -> None:
    """A trunk and two or three overlapping crowns standing on ``ground_z``."""
    bark = world.colour("bark", (0.33, 0.25, 0.18, 1.0))
    height_m = rng.uniform(4.0, 8.0)
    world.geoms.append(Geom("cylinder", (x, y, ground_z + height_m * 0.3), (rng.uniform(0.12, 0.2), height_m * 0.3), bark))
    shadow = world.colour("blob_shadow", (0.0, 0.0, 0.0, 0.45))
    world.geoms.append(Geom("cylinder", (x, y, ground_z + 0.01), (2.0, 0.002), shadow))
    for _ in range(rng.integers(2, 4)):
        radius = rng.uniform(1.2, 2.4)
        dx, dy = rng.normal(0, 0.5, 2)
        z = ground_z + height_m * rng.uniform(0.65, 0.85)
        world.geoms.append(Geom("ellipsoid", (x + dx, y + dy, z), (radius, radius * 0.9, radius * 0.85), "foliage"))


def add_pole(world: World, name: str, x, y, height_m, diameter_m, material: str) -> None:
    """An upright pole, also a scene obstacle."""
    world.geoms.append(Geom("cylinder", (x, y, height_m / 2), (diameter_m / 2, height_m / 2), material))
    world.obstacles.append(
        {"name": name, "position": [round(x, 3), round(y, 3), 0.0], "size": [diameter_m, diameter_m, height_m], "shape": "cylinder", "yaw_deg": 0.0}
    )


def add_parked_car(world: World, rng: np.random.Generator, name: str, preset: VehiclePreset, x, y, yaw_rad) -> None:
    """A parked car at its reference point pose, also a scene obstacle (its shell box)."""
    world.geoms += place(vehicle_geoms(world, preset, paint_material(world, rng, f"paint_{name}")), x, y, yaw_rad)
    cx = x + preset.body_centre_x_m * np.cos(yaw_rad)
    cy = y + preset.body_centre_x_m * np.sin(yaw_rad)
    world.obstacles.append(
        {
            "name": name,
            "position": [round(float(cx), 3), round(float(cy), 3), 0.0],
            "size": [preset.length_m, preset.width_m, preset.height_m],
            "shape": "box",
            "yaw_deg": round(float(np.degrees(yaw_rad)), 3),
        }
    )


def stripe(world: World, material: str, a_xy, b_xy, width_m: float, z: float = MARK_Z) -> None:
    """A straight paint stripe from ``a_xy`` to ``b_xy``."""
    (ax, ay), (bx, by) = a_xy, b_xy
    length = float(np.hypot(bx - ax, by - ay))
    yaw = float(np.arctan2(by - ay, bx - ax))
    world.geoms.append(Geom("box", ((ax + bx) / 2, (ay + by) / 2, z), (length / 2, width_m / 2, MARK_Z), material, yaw_quat(yaw)))
