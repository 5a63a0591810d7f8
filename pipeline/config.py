"""The scene file: validation, path resolution, and the per-stage config it may override.

``scene.yaml`` holds the fields of :class:`stages.scene.Scene` plus an optional ``stages``
mapping of stage name to config fields, e.g. ``stages: {ingest: {gps_margin_s: 10}}``.
"""
from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, TypeAdapter, create_model

from pipeline.registry import STAGES
from stages.config import load_yaml, validate_record
from stages.errors import InputError
from stages.geodesy import EnuFrame
from stages.scene import SCENE_ADAPTER, Scene, plain_name
from stages.simulate.presets import vehicle_preset
from stages.trajectory import read_trajectory

SCENE_FILE = "scene.yaml"


def _stage_configs_model() -> type[BaseModel]:
    fields: dict[str, Any] = {s.name: (s.config, s.config()) for s in STAGES}
    return create_model("StageConfigs", __config__=ConfigDict(extra="forbid"), **fields)


StageConfigs = _stage_configs_model()


def scene_path(clip_or_scene: Path) -> Path:
    """A clip folder means its ``scene.yaml``; a file is the scene file itself."""
    path = Path(clip_or_scene)
    if path.is_dir():
        path = path / SCENE_FILE
    if not path.is_file():
        raise InputError(path, "no such scene file")
    return path


def _resolve(scene_file: Path, field: str, value: Path | None) -> Path | None:
    """An input path made absolute against the scene's folder; it must stay inside it, also
    once symlinks are followed, and exist. The path keeps its own name (its suffix says its format)."""
    if value is None:
        return None
    folder = Path(os.path.abspath(scene_file.parent))
    absolute = Path(os.path.normpath(folder / value))
    if not absolute.is_relative_to(folder):
        raise InputError(scene_file, f"field '{field}': path '{value}' escapes the scene's folder")
    target = absolute.resolve()
    if not target.is_relative_to(folder.resolve()):
        raise InputError(scene_file, f"field '{field}': path '{value}' escapes the scene's folder (a link to {target})")
    if not absolute.is_file():
        raise InputError(scene_file, f"field '{field}': no such file '{value}'")
    return absolute


def resolve_paths(scene_file: Path, scene: Scene) -> Scene:
    vehicles = [
        replace(v, trajectory=_resolve(scene_file, f"vehicles.{i}.trajectory", v.trajectory))
        for i, v in enumerate(scene.vehicles)
    ]
    return replace(
        scene,
        video=_resolve(scene_file, "video", scene.video),
        gps=_resolve(scene_file, "gps", scene.gps),
        camera=_resolve(scene_file, "camera", scene.camera),
        ego=replace(scene.ego, trajectory=_resolve(scene_file, "ego.trajectory", scene.ego.trajectory)),
        vehicles=vehicles,
    )


def _frame(scene: Scene) -> EnuFrame | None:
    return EnuFrame(scene.origin.lat, scene.origin.lon, scene.origin.alt) if scene.origin else None


def check_vehicles(scene_file: Path, scene: Scene) -> None:
    """Every vehicle's preset and overrides valid and its trajectory file readable, also of the
    vehicles no stage simulates yet, so a bad file is refused before any stage runs."""
    frame = _frame(scene)
    for where, vehicle in [("ego", scene.ego), *((f"vehicles.{i}", v) for i, v in enumerate(scene.vehicles))]:
        vehicle_preset(vehicle.preset, vehicle.overrides, scene_file, where)
        if vehicle.trajectory is not None:
            read_trajectory(vehicle.trajectory, frame)


def resolve_stage_paths(scene_file: Path, scene: Scene, configs: BaseModel) -> BaseModel:
    """The simulate stage's trajectory file, like every file the scene names, lies in its folder
    and is read at once."""
    simulate = configs.simulate
    trajectory = _resolve(scene_file, "stages.simulate.trajectory", simulate.trajectory)
    if trajectory is None:
        return configs
    read_trajectory(trajectory, _frame(scene))
    return configs.model_copy(update={"simulate": replace(simulate, trajectory=trajectory)})


def load_scene(clip_or_scene: Path) -> tuple[Path, Scene, BaseModel]:
    """Read, validate and resolve a scene file: (its path, the scene, the stage configs)."""
    path = scene_path(clip_or_scene)
    data = load_yaml(path)
    stage_data = data.pop("stages", None) or {}
    data.setdefault("name", plain_name(Path(os.path.abspath(path)).parent.name))
    scene = resolve_paths(path, validate_record(path, SCENE_ADAPTER, data))
    if scene.video_start_utc is not None and scene.video_start_utc.tzinfo is None:
        raise InputError(path, "field 'video_start_utc': needs a time zone, e.g. 2026-05-14T09:30:00Z")
    check_vehicles(path, scene)
    if not isinstance(stage_data, dict):
        raise InputError(path, "field 'stages': expected a mapping of stage name to settings")
    configs = resolve_stage_paths(path, scene, validate_record(path, TypeAdapter(StageConfigs), stage_data))
    return path, scene, configs


def with_override(fields: dict, dotted: str, value: str) -> dict:
    """``fields`` with one ``--set`` applied; ``servo.position_gain_1_s2`` reaches a nested config."""
    head, _, rest = dotted.partition(".")
    if not rest:
        return {**fields, head: value}
    inner = fields.get(head)
    return {**fields, head: with_override(inner if isinstance(inner, dict) else {}, rest, value)}


def stage_config_from(name: str, fields: dict, source: Path, overrides: dict[str, str] | None = None):
    """A stage's config from resolved fields plus ``--set`` overrides, validated."""
    spec = next(s for s in STAGES if s.name == name)
    merged = dict(fields)
    for dotted, value in (overrides or {}).items():
        merged = with_override(merged, dotted, value)
    return validate_record(source, TypeAdapter(spec.config), merged)
