"""The scene: the inputs of a run (video, GPS, camera file) and the vehicles and obstacles in it.

The pipeline validates ``scene.yaml`` into these records and writes the resolved scene (absolute
paths) to ``scene.json`` in the run folder; stages read it back with :meth:`Run.scene`.
"""
from __future__ import annotations

import json
import re
from dataclasses import field
from datetime import datetime
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, Field, PositiveFloat, TypeAdapter

from stages.config import Altitude, FieldProblem, Latitude, Longitude, stage_config

PLAIN_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}")
"""A name that is one folder name anywhere: no separators, not hidden, not '.' or '..'."""


def _plain(name: str) -> str:
    if not PLAIN_NAME.fullmatch(name):
        raise ValueError("must be a plain folder name: 1-100 letters, digits, '.', '_' or '-', not starting with '.'")
    return name


PlainName = Annotated[str, AfterValidator(_plain)]


def plain_name(text: str) -> str:
    """``text`` made a plain name: other characters and a leading dot become '_'."""
    name = re.sub(r"[^A-Za-z0-9._-]", "_", text)[:100]
    return "_" + name[1:] if name.startswith(".") else name or "scene"


@stage_config
class Origin:
    """A fixed local ENU origin (WGS84 degrees, metres above the ellipsoid)."""

    lat: Latitude
    lon: Longitude
    alt: Altitude = 0.0


@stage_config
class VehicleSpec:
    """A vehicle of the scene: a preset, overrides of its fields, and (for others) a trajectory."""

    name: Annotated[str, Field(min_length=1)]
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
    size: tuple[PositiveFloat, PositiveFloat, PositiveFloat]
    """Box: length, width, height; cylinder: diameter, diameter, height (metres)."""
    shape: Literal["box", "cylinder"] = "box"
    yaw_deg: float = 0.0


@stage_config
class Scene:
    """Everything a run starts from. Paths are relative to the scene file's folder."""

    name: PlainName
    """Names the run folder (``outputs/<name>``) by default."""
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

    def __post_init__(self):
        if self.video_start_utc is not None and self.time_offset_s is not None:
            raise FieldProblem("time_offset_s", "give either video_start_utc or time_offset_s, not both")
        seen = {self.ego.name}
        for i, vehicle in enumerate(self.vehicles):
            if vehicle.name in seen:
                raise FieldProblem(f"vehicles.{i}.name", f"'{vehicle.name}' is already the name of another vehicle")
            seen.add(vehicle.name)


SCENE_ADAPTER = TypeAdapter(Scene)


def load_scene_json(path: Path) -> Scene:
    return SCENE_ADAPTER.validate_python(json.loads(Path(path).read_text()))
