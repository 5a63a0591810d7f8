"""The vehicle model (paper section 3): an MJCF builder from a preset, and the car's handles.

An H-shaped chassis (a spine between the axles and two axle beams) carries a wheel at each corner.
Every wheel hangs on a translational suspension axis perpendicular to the ground whose spring
carries the car's weight; each wheel rolls on its own hinge; the front wheels also turn on a
steering hinge. Drive torque acts on the front wheels' rolling hinges through motors; braking is
dry friction on the same hinges (set per control step: a brake resists rotation and can never spin
a wheel backwards); a constant dry friction on every rolling hinge is the rolling resistance. A car-shaped box
shell covers it, with a three-part front bumper (left, centre, right), each part on its own
sliding and turning joints with a stiff spring, ready for crash deformation.

The body frame of the chassis is the vehicle's reference point: the rear-axle centre on the ground
(x forward, y left, z up), so the free joint's position is the simulated trajectory directly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from stages.simulate.ground import GROUND_GEOM, Ground
from stages.simulate.presets import VehiclePreset

GRAVITY_M_S2 = 9.81
CORNERS = ("fl", "fr", "rl", "rr")
FRONT = ("fl", "fr")

# Collision bit masks: tyres touch only the ground; shells touch only shells and obstacles.
GROUND_BITS, TYRE_BITS, SHELL_BITS = 1, 2, 4

STEER_KP_NM_RAD = 8e3
STEER_KV_NMS_RAD = 300.0
BUMPER_STIFFNESS_N_M = 2e5
BUMPER_DAMPING_NS_M = 5e3
BUMPER_MASS_KG = 5.0
SUSPENSION_TRAVEL_M = 0.15
BRAKE_SOLREF_S = 0.004
"""Brake (dry friction) constraint time constant: the stiffest a 2 ms step allows, against creep."""
TYRE_SOLREF_S = 0.008
"""Tyre contact time constant: 0.4 of MuJoCo's default, so a loaded tyre sinks ~0.5 mm, not ~3 mm."""


def _f(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _box_inertia(mass: float, lx: float, ly: float, lz: float) -> tuple[float, float, float]:
    return (mass * (ly**2 + lz**2) / 12, mass * (lx**2 + lz**2) / 12, mass * (lx**2 + ly**2) / 12)


def sprung_mass_kg(p: VehiclePreset) -> float:
    """The chassis' own mass: the preset's less the wheels, uprights (1 kg each) and bumper parts."""
    return p.mass_kg - 4 * (p.wheel_mass_kg + 1.0) - 3 * BUMPER_MASS_KG


def rolling_resistance_nm(p: VehiclePreset) -> float:
    """Rolling resistance as a dry-friction torque on each rolling hinge (a quarter of the weight)."""
    return p.rolling_resistance * p.mass_kg / 4 * GRAVITY_M_S2 * p.wheel_radius_m


def _wheel_mjcf(name: str, corner: str, p: VehiclePreset) -> str:
    """One corner: suspension slide (and steering hinge in front), then the rolling wheel."""
    front = corner in FRONT
    x = p.wheelbase_m if front else 0.0
    y = p.track_m / 2 * (1 if corner.endswith("l") else -1)
    r = p.wheel_radius_m
    corner_mass = sprung_mass_kg(p) / 4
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
        <inertial pos="0 0 0" mass="1" diaginertia="0.05 0.05 0.05"/>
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
    """Three bumper parts across the front, each sliding along x and turning about z on stiff springs."""
    depth = 0.15
    x = p.wheelbase_m + p.front_overhang_m - depth / 2
    half_w = p.width_m / 6 - 0.01  # a gap between parts: neighbours do not touch until deformed
    z = (shell_bottom_m + shell_top_m) / 2
    parts = []
    for part, y in (("left", p.width_m / 3), ("centre", 0.0), ("right", -p.width_m / 3)):
        parts.append(f"""
      <body name="{name}bumper_{part}" pos="{_f(x, y, z)}">
        <inertial pos="0 0 0" mass="{BUMPER_MASS_KG}" diaginertia="0.05 0.05 0.05"/>
        <joint name="{name}bumper_{part}_slide" type="slide" axis="1 0 0" stiffness="{BUMPER_STIFFNESS_N_M:.6g}"
               damping="{BUMPER_DAMPING_NS_M:.6g}" range="-0.4 0.1"/>
        <joint name="{name}bumper_{part}_turn" type="hinge" axis="0 0 1" stiffness="{BUMPER_STIFFNESS_N_M * 0.05:.6g}"
               damping="{BUMPER_DAMPING_NS_M * 0.05:.6g}" range="-0.5 0.5"/>
        <geom name="{name}bumper_{part}" type="box" size="{_f(depth / 2, half_w, (shell_top_m - shell_bottom_m) / 2)}"
              contype="{SHELL_BITS}" conaffinity="{SHELL_BITS}" material="bumper"/>
      </body>""")
    return "".join(parts)


def vehicle_mjcf(name: str, p: VehiclePreset, pos: tuple[float, float, float], yaw_rad: float) -> tuple[str, str, str]:
    """The vehicle's body tree, actuators and collision exclusions as MJCF fragments.

    ``name`` prefixes every element (e.g. ``"ego/"``) so several vehicles share one world.
    """
    r = p.wheel_radius_m
    sprung = sprung_mass_kg(p)
    bottom, waist, top = 0.6 * r, 0.55 * p.height_m, p.height_m
    body_len = p.length_m - 0.15
    body_x = -p.rear_overhang_m + body_len / 2
    cabin_len = 0.55 * p.length_m
    body = f"""
    <body name="{name}chassis" pos="{_f(*pos)}" quat="{_f(math.cos(yaw_rad / 2), 0, 0, math.sin(yaw_rad / 2))}">
      <freejoint name="{name}root"/>
      <inertial pos="{_f(p.wheelbase_m / 2, 0, p.com_height_m)}" mass="{sprung:.6g}"
                diaginertia="{_f(*_box_inertia(sprung, p.length_m, p.width_m, p.height_m))}"/>
      <geom type="capsule" fromto="{_f(0, 0, r, p.wheelbase_m, 0, r)}" size="0.05" contype="0" conaffinity="0" material="frame"/>
      <geom type="capsule" fromto="{_f(0, -p.track_m / 2, r, 0, p.track_m / 2, r)}" size="0.04" contype="0" conaffinity="0" material="frame"/>
      <geom type="capsule" fromto="{_f(p.wheelbase_m, -p.track_m / 2, r, p.wheelbase_m, p.track_m / 2, r)}" size="0.04" contype="0" conaffinity="0" material="frame"/>
      <geom name="{name}shell" type="box" pos="{_f(body_x, 0, (bottom + waist) / 2)}" size="{_f(body_len / 2, p.width_m / 2, (waist - bottom) / 2)}"
            contype="{SHELL_BITS}" conaffinity="{SHELL_BITS}" material="paint"/>
      <geom name="{name}cabin" type="box" pos="{_f(body_x - 0.05 * p.length_m, 0, (waist + top) / 2)}"
            size="{_f(cabin_len / 2, 0.45 * p.width_m, (top - waist) / 2)}" contype="{SHELL_BITS}" conaffinity="{SHELL_BITS}" material="glass"/>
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
    excludes = f"""
    <exclude body1="{name}bumper_left" body2="{name}bumper_centre"/>
    <exclude body1="{name}bumper_centre" body2="{name}bumper_right"/>"""
    return body, actuators, excludes


def world_mjcf(vehicles: list[tuple[str, VehiclePreset, tuple[float, float, float], float]], ground: Ground, timestep_s: float) -> str:
    """A complete MJCF world: options, the ground, and each ``(name, preset, pos, yaw)`` vehicle.

    implicitfast + Newton was 1.4-2.6x faster than Euler + PGS for this model; above ~5 ms the
    contact time constant (clamped to 2 timesteps) lets tyres sink several millimetres. Elliptic
    friction cones with impratio 10 stiffen the tyres' grip against creep: a braked sedan on a 10 %
    slope creeps 2 mm/s instead of 80 mm/s. The sparse Jacobian stepped this car ~10 % faster.
    """
    parts = [vehicle_mjcf(*v) for v in vehicles]
    return f"""<mujoco model="reenact">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep_s:.6g}" integrator="implicitfast" solver="Newton" jacobian="sparse" cone="elliptic" impratio="10"/>
  <visual><global offwidth="1280" offheight="720"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512" rgb1="0.32 0.32 0.34" rgb2="0.36 0.36 0.38"/>
    <material name="road" texture="grid" texrepeat="200 200" texuniform="false"/>
    <material name="paint" rgba="0.75 0.12 0.1 0.6"/>
    <material name="glass" rgba="0.2 0.3 0.4 0.5"/>
    <material name="bumper" rgba="0.15 0.15 0.15 1"/>
    <material name="frame" rgba="0.5 0.5 0.5 1"/>
    <material name="tyre" rgba="0.08 0.08 0.08 1"/>
    {ground.mjcf_asset()}
  </asset>
  <worldbody>
    <light pos="0 0 100" dir="0 0 -1" directional="true"/>
    {ground.mjcf_geom(GROUND_BITS, TYRE_BITS, max((v[1].tyre_friction for v in vehicles), default=1.0))}
    {"".join(b for b, _, _ in parts)}
  </worldbody>
  <actuator>{"".join(a for _, a, _ in parts)}
  </actuator>
  <contact>{"".join(e for _, _, e in parts)}
  </contact>
</mujoco>
"""


def ackermann_angles(steer_rad: float, wheelbase_m: float, track_m: float) -> tuple[float, float]:
    """Left and right road-wheel angles whose axes meet on the rear axle for a bicycle angle."""
    if abs(steer_rad) < 1e-9:
        return 0.0, 0.0
    turn_radius = wheelbase_m / math.tan(steer_rad)  # signed: > 0 turning left
    return (
        math.atan(wheelbase_m / (turn_radius - track_m / 2)),
        math.atan(wheelbase_m / (turn_radius + track_m / 2)),
    )


def max_bicycle_steer_rad(p: VehiclePreset) -> float:
    """The bicycle (axle-centre) angle at which the inner wheel reaches the preset's limit."""
    return math.atan(p.wheelbase_m / (p.wheelbase_m / math.tan(p.max_steer_rad) + p.track_m / 2))


@dataclass
class VehicleState:
    """The reference point's pose and motion (world frame, SI units)."""

    x: float
    y: float
    z: float
    yaw: float
    speed: float
    """Forward speed (m/s), negative when rolling backwards."""
    yaw_rate: float


class Vehicle:
    """A vehicle in a compiled world: reads its state, spawns it, and applies commands."""

    def __init__(self, model: mujoco.MjModel, name: str, preset: VehiclePreset):
        self.preset = preset
        self.name = name
        root = model.joint(f"{name}root")
        self.qpos_adr = int(root.qposadr[0])
        self.dof_adr = int(root.dofadr[0])
        self.spin_dofs = [int(model.joint(f"{name}{c}_spin").dofadr[0]) for c in CORNERS]
        self.front_spin_dofs = self.spin_dofs[:2]
        self.steer_act = [model.actuator(f"{name}{c}_steer").id for c in FRONT]
        self.drive_act = [model.actuator(f"{name}{c}_drive").id for c in FRONT]
        self.model = model
        self.rolling_resistance_nm = rolling_resistance_nm(preset)
        self.max_steer_rad = max_bicycle_steer_rad(preset)

    def spawn(self, data: mujoco.MjData, x: float, y: float, z: float, yaw: float, speed: float) -> None:
        """Place the car at a pose moving forward at ``speed``, wheels spinning to match."""
        a, v = self.qpos_adr, self.dof_adr
        data.qpos[a : a + 7] = (x, y, z, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        data.qvel[v : v + 6] = (speed * math.cos(yaw), speed * math.sin(yaw), 0.0, 0.0, 0.0, 0.0)
        data.qvel[self.spin_dofs] = speed / self.preset.wheel_radius_m

    def state(self, data: mujoco.MjData) -> VehicleState:
        a, v = self.qpos_adr, self.dof_adr
        qw, qx, qy, qz = data.qpos[a + 3 : a + 7]
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        vx, vy = data.qvel[v], data.qvel[v + 1]
        return VehicleState(
            float(data.qpos[a]), float(data.qpos[a + 1]), float(data.qpos[a + 2]), yaw,
            float(vx * math.cos(yaw) + vy * math.sin(yaw)), float(data.qvel[v + 5]),
        )  # fmt: skip

    def apply(self, data: mujoco.MjData, steer_rad: float, wheel_torque_nm: float, hold: bool) -> None:
        """Steer (bicycle angle, split by Ackermann) and drive or brake each front wheel.

        A positive torque drives through the motors; a negative one brakes. A brake is dry
        friction on the wheel's rolling hinge (MuJoCo's joint friction loss, a constraint): it
        opposes rotation up to its torque, stops the wheel and never spins it backwards, so it
        also holds a standstill without creep (``hold`` applies the full brake).
        """
        p = self.preset
        left, right = ackermann_angles(steer_rad, p.wheelbase_m, p.track_m)
        data.ctrl[self.steer_act[0]] = left
        data.ctrl[self.steer_act[1]] = right
        drive = 0.0 if hold else min(max(wheel_torque_nm, 0.0), p.max_drive_torque_nm)
        brake = p.max_brake_torque_nm if hold else min(max(-wheel_torque_nm, 0.0), p.max_brake_torque_nm)
        data.ctrl[self.drive_act[0]] = drive
        data.ctrl[self.drive_act[1]] = drive
        self.model.dof_frictionloss[self.front_spin_dofs] = self.rolling_resistance_nm + brake


def compile_world(xml: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Compile an MJCF string into a model and data, single-threaded."""
    model = mujoco.MjModel.from_xml_string(xml)
    return model, mujoco.MjData(model)


def wheel_spin_inertia_kg_m2(p: VehiclePreset) -> float:
    return p.wheel_mass_kg * p.wheel_radius_m**2 / 2


def effective_mass_kg(p: VehiclePreset) -> float:
    """The car's mass plus its four wheels' spin inertia reflected to the contact patch."""
    return p.mass_kg + 4 * wheel_spin_inertia_kg_m2(p) / p.wheel_radius_m**2


def ground_geom_id(model: mujoco.MjModel) -> int:
    return model.geom(GROUND_GEOM).id

