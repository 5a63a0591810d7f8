"""Vehicle presets: the dimensions and limits of a car class (paper section 3).

The reference point of every vehicle is the centre of its rear axle on the ground: trajectories,
ground truth and simulation outputs all give that point. The body spans ``-rear_overhang_m`` to
``wheelbase_m + front_overhang_m`` along the vehicle's x axis (x forward, y left, z up).
"""
from __future__ import annotations

from dataclasses import fields, replace

from stages.config import stage_config
from stages.errors import InputError


@stage_config
class VehiclePreset:
    name: str
    length_m: float
    width_m: float
    height_m: float
    wheelbase_m: float
    track_m: float
    rear_overhang_m: float
    wheel_radius_m: float
    mass_kg: float
    com_height_m: float
    max_steer_rad: float
    """Road-wheel angle limit of the inner front wheel."""
    max_steer_rate_rad_s: float
    max_drive_torque_nm: float
    """Per driven (front) wheel."""
    max_brake_torque_nm: float
    """Per front wheel; the brakes act on the front wheels only, as the drive does (paper sec. 3)."""
    tyre_friction: float
    wheel_mass_kg: float = 20.0
    """Unsprung mass per corner (wheel, tyre, upright); part of ``mass_kg``."""
    suspension_frequency_hz: float = 1.5
    """Natural frequency of the sprung mass on one corner's spring (1-2 Hz for road cars)."""
    suspension_damping_ratio: float = 0.4
    """Damping ratio of one corner's suspension damper."""
    rolling_resistance: float = 0.012
    """Rolling resistance coefficient (force / weight); makes a car with no torque coast to a stop."""

    @property
    def front_overhang_m(self) -> float:
        return self.length_m - self.wheelbase_m - self.rear_overhang_m

    @property
    def body_centre_x_m(self) -> float:
        """x of the body's centre from the reference point (rear axle)."""
        return self.length_m / 2 - self.rear_overhang_m


PRESETS: dict[str, VehiclePreset] = {
    p.name: p
    for p in (
        VehiclePreset("sedan", 4.70, 1.82, 1.45, 2.80, 1.56, 1.00, 0.32, 1500, 0.55, 0.60, 0.8, 1500, 2500, 1.0),
        VehiclePreset("suv", 4.80, 1.95, 1.75, 2.90, 1.65, 1.05, 0.36, 2100, 0.70, 0.58, 0.8, 1900, 3400, 1.0),
        VehiclePreset("van", 5.30, 2.00, 2.20, 3.30, 1.72, 1.10, 0.35, 2500, 0.80, 0.55, 0.7, 2000, 3900, 0.9),
    )
}


def vehicle_preset(name: str, overrides: dict[str, float] | None = None) -> VehiclePreset:
    """A preset by name with a scene's overrides applied; unknown names or fields are input errors."""
    if name not in PRESETS:
        raise InputError(None, f"unknown vehicle preset '{name}' (known: {', '.join(PRESETS)})")
    known = {f.name for f in fields(VehiclePreset)} - {"name"}
    unknown = set(overrides or {}) - known
    if unknown:
        raise InputError(None, f"unknown vehicle preset field(s) {sorted(unknown)} (known: {sorted(known)})")
    return replace(PRESETS[name], **(overrides or {}))
