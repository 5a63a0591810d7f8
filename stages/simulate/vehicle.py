"""The vehicle model (paper section 3): an MJCF builder from a preset (its handles: :mod:`fleet`).

An H-shaped chassis (a spine between the axles and two axle beams) carries a wheel at each corner.
Every wheel hangs on a translational suspension axis perpendicular to the ground whose spring
carries the car's weight; each wheel rolls on its own hinge; the front wheels also turn on a
steering hinge. Drive torque acts on the front wheels' rolling hinges through motors (paper
sec. 3); braking is dry friction on every wheel's rolling hinge (set per control step: a brake
resists rotation and can never spin a wheel backwards), split front/rear by the preset and, with
``brakes: abs``, limited per wheel so the wheel keeps rolling; a constant dry friction on every
rolling hinge is the rolling resistance. A car-shaped box shell covers it, with a three-part
bumper at each end, each part on its own sliding and turning joints held by its crush resistance
(:mod:`bumpers`): the crash deformation.

The body frame of the chassis is the vehicle's reference point: the rear-axle centre on the ground
(x forward, y left, z up), so the free joint's position is the simulated trajectory directly.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal
from xml.sax.saxutils import escape

import numpy as np

from stages.scene import ObstacleSpec
from stages.simulate import bumpers
from stages.simulate.ground import Ground
from stages.simulate.presets import BUMPER_MASS_KG, UPRIGHT_MASS_KG, VehiclePreset, sprung_mass_kg

GRAVITY_M_S2 = 9.81
CORNERS = ("fl", "fr", "rl", "rr")
FRONT = ("fl", "fr")
DRIVEN_WHEELS = len(FRONT)
"""The front wheels drive (paper sec. 3)."""

# Collision bit masks: tyres touch only the ground; shells touch only shells and obstacles.
GROUND_BITS, TYRE_BITS, SHELL_BITS = 1, 2, 4

STEER_KP_NM_RAD = 8e3
STEER_KV_NMS_RAD = 300.0
BUMPER_DAMPING_NS_M = 5e3
BUMPER_HOLD_N_M = 2e5
BUMPER_HOLD_NM_RAD = 2e3
"""The springs that hold a bumper part at its set while no crash is near (its yield friction is
then off, which keeps the solver small): inertia moves it by a quarter of a millimetre. Stiffer
turning springs ring at a 2 ms step (a part's yaw inertia is ~0.15 kg m^2)."""
CRASH_SOLREF_S = 0.004
"""Crash contacts as stiff as a 2 ms step allows (two steps): the cars overlap less than they crush."""
CRASH_CLASS = "crash"  # the MJCF default class of every crash geom: shell, cabin, bumper part, obstacle
CRASH_FRICTION = 0.5
"""Sliding friction between crash bodies: the "inter-vehicle friction" of impact models, which
reconstruction software leaves to its user (M. Marine, SAE 2007-01-0744); MuJoCo's 1.0 is no
measurement. 0.5 against 0.4, 0.6 and 1.0: ``stages/simulate/README.md``, "Inter-vehicle friction"."""

SUSPENSION_TRAVEL_M = 0.15
BRAKE_SOLREF_S = 0.004
"""Brake (dry friction) constraint time constant: the stiffest a 2 ms step allows, against creep."""
TYRE_SOLREF_S = 0.008
"""Tyre contact time constant: 0.4 of MuJoCo's default, so a loaded tyre sinks ~0.5 mm, not ~3 mm."""
ABS_GRIP_SHARE = 0.95
"""With ``brakes: abs``, a wheel's brake torque is at most this share of what its tyre's grip
resists (normal force x friction x radius), so the wheel keeps rolling at the edge of the grip."""

BrakeMode = Literal["abs", "locked"]
"""``abs``: every wheel's brake limited to its tyre's grip (rolls); ``locked``: the brakes as
commanded, so a hard stop locks the wheels and the car slides."""


def _f(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _attribute(text: str) -> str:
    """``text`` escaped for an XML attribute value (a name from a scene file)."""
    return escape(text, {'"': "&quot;"})


def _box_inertia(mass: float, lx: float, ly: float, lz: float) -> tuple[float, float, float]:
    return (mass * (ly**2 + lz**2) / 12, mass * (lx**2 + lz**2) / 12, mass * (lx**2 + ly**2) / 12)


def rolling_resistance_nm(p: VehiclePreset) -> float:
    """Rolling resistance as a dry-friction torque on each rolling hinge (a quarter of the weight)."""
    return p.rolling_resistance * p.mass_kg / 4 * GRAVITY_M_S2 * p.wheel_radius_m


def brake_shares(p: VehiclePreset) -> np.ndarray:
    """Each wheel's share of the total brake torque, in CORNERS order: the front/rear split halved."""
    s = p.brake_front_share
    return np.array([s, s, 1 - s, 1 - s]) / 2


def max_brake_torques_nm(p: VehiclePreset) -> np.ndarray:
    """Each wheel's brake torque limit: the preset's on a front wheel, the split's on a rear one."""
    return brake_shares(p) * (2 * p.max_brake_torque_nm / p.brake_front_share)


def _wheel_mjcf(name: str, corner: str, p: VehiclePreset) -> str:
    """One corner: suspension slide (and steering hinge in front), then the rolling wheel."""
    front = corner in FRONT
    x = p.wheelbase_m if front else 0.0
    y = p.track_m / 2 * (1 if corner.endswith("l") else -1)
    r = p.wheel_radius_m
    corner_mass = sprung_mass_kg(p) / 4 + len(bumpers.PART_NAMES) * BUMPER_MASS_KG / 4  # what the spring carries
    stiffness = corner_mass * (2 * math.pi * p.suspension_frequency_hz) ** 2
    damping = 2 * p.suspension_damping_ratio * math.sqrt(stiffness * corner_mass)
    # springref is negative by the static deflection so the loaded wheel rests at q = 0.
    springref = -corner_mass * GRAVITY_M_S2 / stiffness
    steer = (
        f'<joint name="{name}{corner}_steer" type="hinge" axis="0 0 1" range="{_f(-p.max_steer_rad, p.max_steer_rad)}"/>'
        if front
        else ""
    )
    m_w = p.wheel_mass_kg
    return f"""
      <body name="{name}{corner}_upright" pos="{_f(x, y, r)}">
        <inertial pos="0 0 0" mass="{UPRIGHT_MASS_KG:.6g}" diaginertia="0.05 0.05 0.05"/>
        <joint name="{name}{corner}_susp" type="slide" axis="0 0 1" stiffness="{stiffness:.6g}" damping="{damping:.6g}"
               springref="{springref:.6g}" range="{_f(-SUSPENSION_TRAVEL_M, SUSPENSION_TRAVEL_M)}"/>
        {steer}
        <body name="{name}{corner}_wheel">
          <inertial pos="0 0 0" mass="{m_w:.6g}" diaginertia="{_f(m_w * r * r / 4, m_w * r * r / 2, m_w * r * r / 4)}"/>
          <joint name="{name}{corner}_spin" type="hinge" axis="0 1 0" frictionloss="{rolling_resistance_nm(p):.6g}"
                 solreffriction="{BRAKE_SOLREF_S:.6g} 1" solimpfriction="0.99 0.999 0.001"/>
          <geom name="{name}{corner}_tyre" type="sphere" size="{r:.6g}" contype="{TYRE_BITS}" conaffinity="{GROUND_BITS}"
                friction="{p.tyre_friction:.6g} 0.005 0.0001" condim="3" solref="{TYRE_SOLREF_S:.6g} 1" rgba="0 0 0 0" group="3"/>
          <geom type="cylinder" size="{_f(r, 0.11)}" euler="1.5708 0 0" contype="0" conaffinity="0" material="tyre"/>
        </body>
      </body>"""


def _bumper_mjcf(name: str, p: VehiclePreset, shell_bottom_m: float, shell_top_m: float) -> str:
    """Three bumper parts across each end, each sliding along x and turning about z, held by its
    crush resistance (:mod:`bumpers`: friction loss set per physics step)."""
    half_w = p.width_m / 6 - 0.01  # a gap between parts: neighbours do not touch until deformed
    z = (shell_bottom_m + shell_top_m) / 2
    size = _f(bumpers.THICKNESS_M / 2, half_w, (shell_top_m - shell_bottom_m) / 2)
    inertia = _f(*_box_inertia(BUMPER_MASS_KG, bumpers.THICKNESS_M, 2 * half_w, shell_top_m - shell_bottom_m))
    parts = []
    ends = [end for end in bumpers.ENDS for _ in bumpers.PARTS]
    for part, end, (x, y) in zip(bumpers.PART_NAMES, ends, bumpers.part_origins_xy_m(p)):
        slide = _f(*sorted((0.0, bumpers.INWARD[end] * bumpers.crush_depth_m(p, end))))
        part_name = f"{name}{part}"
        parts.append(f"""
      <body name="{part_name}" pos="{_f(x, y, z)}">
        <inertial pos="0 0 0" mass="{BUMPER_MASS_KG}" diaginertia="{inertia}"/>
        <joint name="{part_name}_slide" type="slide" axis="1 0 0" range="{slide}" stiffness="{BUMPER_HOLD_N_M:.6g}"
               solreflimit="{BRAKE_SOLREF_S:.6g} 1" solimplimit="0.99 0.999 0.001" damping="{BUMPER_DAMPING_NS_M:.6g}"
               solreffriction="{BRAKE_SOLREF_S:.6g} 1" solimpfriction="0.99 0.999 0.001"/>
        <joint name="{part_name}_turn" type="hinge" axis="0 0 1" range="-0.5 0.5" stiffness="{BUMPER_HOLD_NM_RAD:.6g}"
               damping="{BUMPER_DAMPING_NS_M * 0.05:.6g}" solreffriction="{BRAKE_SOLREF_S:.6g} 1" solimpfriction="0.99 0.999 0.001"/>
        <geom name="{part_name}" type="box" size="{size}" class="{CRASH_CLASS}" material="bumper"/>
      </body>""")
    return "".join(parts)


def _bumper_excludes(name: str) -> str:
    """Neighbouring parts of one end do not collide with each other."""
    pairs = [(f"bumper_{end}_{a}", f"bumper_{end}_{b}") for end in bumpers.ENDS for a, b in zip(bumpers.PARTS, bumpers.PARTS[1:])]
    return "".join(f'\n    <exclude body1="{name}{a}" body2="{name}{b}"/>' for a, b in pairs)


def vehicle_mjcf(name: str, p: VehiclePreset, pos: tuple[float, float, float], yaw_rad: float) -> tuple[str, str, str]:
    """The vehicle's body tree, actuators and collision exclusions as MJCF fragments.

    ``name`` prefixes every element (e.g. ``"ego/"``) so several vehicles share one world.
    """
    r = p.wheel_radius_m
    sprung = sprung_mass_kg(p)
    bottom, waist, top = 0.6 * r, 0.55 * p.height_m, p.height_m
    # the shell ends where the bumpers' crush zones begin, so a crushed part does not meet it
    shell_front = bumpers.end_x_m(p, "front") - bumpers.THICKNESS_M - bumpers.crush_depth_m(p, "front")
    shell_rear = bumpers.end_x_m(p, "rear") + bumpers.THICKNESS_M + bumpers.crush_depth_m(p, "rear")
    body_len, body_x = shell_front - shell_rear, (shell_front + shell_rear) / 2
    cabin_len = 0.55 * p.length_m
    body = f"""
    <body name="{name}chassis" pos="{_f(*pos)}" quat="{_f(math.cos(yaw_rad / 2), 0, 0, math.sin(yaw_rad / 2))}">
      <freejoint name="{name}root"/>
      <inertial pos="{_f(p.wheelbase_m / 2, 0, p.com_height_m)}" mass="{sprung:.6g}"
                diaginertia="{_f(*_box_inertia(sprung, p.length_m, p.width_m, p.height_m))}"/>
      <geom type="capsule" fromto="{_f(0, 0, r, p.wheelbase_m, 0, r)}" size="0.05" contype="0" conaffinity="0" material="frame"/>
      <geom type="capsule" fromto="{_f(0, -p.track_m / 2, r, 0, p.track_m / 2, r)}" size="0.04" contype="0" conaffinity="0" material="frame"/>
      <geom type="capsule" fromto="{_f(p.wheelbase_m, -p.track_m / 2, r, p.wheelbase_m, p.track_m / 2, r)}" size="0.04" contype="0" conaffinity="0" material="frame"/>
      <geom name="{name}shell" type="box" pos="{_f(body_x, 0, (bottom + waist) / 2)}"
            size="{_f(body_len / 2, p.width_m / 2, (waist - bottom) / 2)}" class="{CRASH_CLASS}" material="paint"/>
      <geom name="{name}cabin" type="box" pos="{_f(body_x - 0.05 * p.length_m, 0, (waist + top) / 2)}"
            size="{_f(cabin_len / 2, 0.45 * p.width_m, (top - waist) / 2)}" class="{CRASH_CLASS}" material="glass"/>
      {"".join(_wheel_mjcf(name, c, p) for c in CORNERS)}
      {_bumper_mjcf(name, p, bottom, waist)}
    </body>"""
    actuators = "".join(
        f"""
    <position name="{name}{c}_steer" joint="{name}{c}_steer" kp="{STEER_KP_NM_RAD:.6g}" kv="{STEER_KV_NMS_RAD:.6g}"
              ctrlrange="{_f(-p.max_steer_rad, p.max_steer_rad)}"/>
    <motor name="{name}{c}_drive" joint="{name}{c}_spin" ctrlrange="{_f(0, p.max_drive_torque_nm)}"/>"""
        for c in FRONT
    )
    return body, actuators, _bumper_excludes(name)


def obstacle_mjcf(o: ObstacleSpec) -> str:
    """A static obstacle standing on its base: a box, or an upright cylinder of diameter ``size[0]``.

    It belongs to the world body and collides with vehicle shells only.
    """
    length, width, height = o.size
    x, y, z = o.position
    yaw = math.radians(o.yaw_deg)
    size = _f(length / 2, width / 2, height / 2) if o.shape == "box" else _f(length / 2, height / 2)
    return f"""
    <geom name="obstacle/{_attribute(o.name)}" type="{o.shape}" size="{size}" pos="{_f(x, y, z + height / 2)}"
          quat="{_f(math.cos(yaw / 2), 0, 0, math.sin(yaw / 2))}" class="{CRASH_CLASS}" material="obstacle"/>"""


def world_mjcf(
    vehicles: list[tuple[str, VehiclePreset, tuple[float, float, float], float]],
    ground: Ground,
    timestep_s: float,
    obstacles: Sequence[ObstacleSpec] = (),
    user_slots: int = 0,
    crash_friction: float = CRASH_FRICTION,
) -> str:
    """A complete MJCF world: options, the ground, each ``(name, preset, pos, yaw)`` vehicle, the obstacles,
    ``user_slots`` doubles of ``mjData.userdata`` and the crash geoms' class (``crash_friction``).

    implicitfast + Newton was 1.4-2.6x faster than Euler + PGS for this model; above ~5 ms the
    contact time constant (clamped to 2 timesteps) lets tyres sink several millimetres. Elliptic
    friction cones with impratio 10 stiffen the tyres' grip against creep: a braked sedan on a 10 %
    slope creeps 2 mm/s instead of 80 mm/s. The sparse Jacobian stepped this car ~10 % faster; one
    constraint problem, not an island a car, cut the solver's part of a step 14-17 % (10 and 100 cars).
    """
    parts = [vehicle_mjcf(_attribute(name), *rest) for name, *rest in vehicles]
    return f"""<mujoco model="reenact">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep_s:.6g}" integrator="implicitfast" solver="Newton" jacobian="sparse" cone="elliptic" impratio="10">
    <flag island="disable"/>
  </option>
  <size nuserdata="{user_slots}"/>
  <default>
    <default class="{CRASH_CLASS}"><geom contype="{SHELL_BITS}" conaffinity="{SHELL_BITS}" solref="{CRASH_SOLREF_S:.6g} 1" friction="{crash_friction:.6g} 0.005 0.0001"/></default>
  </default>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512" rgb1="0.32 0.32 0.34" rgb2="0.36 0.36 0.38"/>
    <material name="road" texture="grid" texrepeat="200 200" texuniform="false"/>
    <material name="paint" rgba="0.75 0.12 0.1 0.6"/>
    <material name="glass" rgba="0.2 0.3 0.4 0.5"/>
    <material name="bumper" rgba="0.15 0.15 0.15 1"/>
    <material name="frame" rgba="0.5 0.5 0.5 1"/>
    <material name="tyre" rgba="0.08 0.08 0.08 1"/>
    <material name="obstacle" rgba="0.55 0.5 0.45 1"/>
    {ground.mjcf_asset}
  </asset>
  <worldbody>
    <light pos="0 0 100" dir="0 0 -1" directional="true"/>
    {ground.mjcf_geom(GROUND_BITS, TYRE_BITS, max((v[1].tyre_friction for v in vehicles), default=1.0))}
    {"".join(obstacle_mjcf(o) for o in obstacles)}
    {"".join(b for b, _, _ in parts)}
  </worldbody>
  <actuator>{"".join(a for _, a, _ in parts)}
  </actuator>
  <contact>{"".join(e for _, _, e in parts)}
  </contact>
</mujoco>
"""


def max_bicycle_steer_rad(p: VehiclePreset) -> float:
    """The bicycle (axle-centre) angle at which the inner wheel reaches the preset's limit."""
    return math.atan(p.wheelbase_m / (p.wheelbase_m / math.tan(p.max_steer_rad) + p.track_m / 2))


def wheel_spin_inertia_kg_m2(p: VehiclePreset) -> float:
    return p.wheel_mass_kg * p.wheel_radius_m**2 / 2


def effective_mass_kg(p: VehiclePreset) -> float:
    """The car's mass plus its four wheels' spin inertia reflected to the contact patch."""
    return p.mass_kg + 4 * wheel_spin_inertia_kg_m2(p) / p.wheel_radius_m**2
