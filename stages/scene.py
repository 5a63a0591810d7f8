"""The scene: the inputs of a run (video, GPS, camera file) and the vehicles and obstacles in it.

The pipeline validates ``scene.yaml`` into these records and writes the resolved scene (absolute
paths) to ``scene.json`` in the run folder; stages read it back with :meth:`Run.scene`.
"""
from __future__ import annotations

import json
from dataclasses import field
from datetime import datetime
from pathlib import Path
from typing import Literal

from pydantic import TypeAdapter

from stages.config import stage_config


@stage_config
class Origin:
    """A fixed local ENU origin (WGS84 degrees, metres above the ellipsoid)."""

    lat: float
    lon: float
    alt: float = 0.0


@stage_config
class VehicleSpec:
    """A vehicle of the scene: a preset, overrides of its fields, and (for others) a trajectory."""

    name: str
    preset: str = "sedan"
    trajectory: Path | None = None
    """Trajectory file (CSV t_s, x, y[, z, yaw, speed] in the scene's ENU frame, or GPX)."""
    overrides: dict[str, float] = field(default_factory=dict)
    """Preset fields to replace, e.g. ``mass_kg: 1720``."""


@stage_config
class ObstacleSpec:
    """A static obstacle: a box or an upright cylinder standing on the ground."""

    name: str
    position: tuple[float, float, float]
    """Centre of the obstacle's base in ENU metres."""
    size: tuple[float, float, float]
    """Box: length, width, height; cylinder: diameter, diameter, height (metres)."""
    shape: Literal["box", "cylinder"] = "box"
    yaw_deg: float = 0.0


@stage_config
class Scene:
    """Everything a run starts from. Paths are relative to the scene file's folder."""

    name: str
    video: Path | None = None
    gps: Path | None = None
    camera: Path | None = None
    video_start_utc: datetime | None = None
    """UTC time of the first video frame; GPS times map onto video time through it."""
    time_offset_s: float | None = None
    """Video time of the GPS log's first record, when ``video_start_utc`` is unknown."""
    origin: Origin | None = None
    """ENU origin; the first GPS fix when absent."""
    ego: VehicleSpec = field(default_factory=lambda: VehicleSpec(name="ego"))
    vehicles: list[VehicleSpec] = field(default_factory=list)
    obstacles: list[ObstacleSpec] = field(default_factory=list)


SCENE_ADAPTER = TypeAdapter(Scene)


def load_scene_json(path: Path) -> Scene:
    return SCENE_ADAPTER.validate_python(json.loads(Path(path).read_text()))
