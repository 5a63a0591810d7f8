"""Running stages on a run folder: skip what is unchanged, stage outputs atomically, record it."""
from __future__ import annotations

import inspect
import shutil
import time
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Callable

from pipeline.config import load_scene, stage_config_from
from pipeline.manifest import Manifest, fingerprint, now_utc, sha256_file
from pipeline.registry import BY_NAME, STAGES, StageSpec, stages_until
from stages.artifacts import Run, to_jsonable, write_json
from stages.scene import Scene

Report = Callable[[str], None]


def input_files(scene: Scene, scene_file: Path) -> dict[str, Path]:
    files = {"scene": scene_file, "video": scene.video, "gps": scene.gps, "camera": scene.camera}
    files["ego.trajectory"] = scene.ego.trajectory
    files.update({f"vehicles.{v.name}.trajectory": v.trajectory for v in scene.vehicles})
    return {k: v for k, v in files.items() if v is not None}


def prepare_run(clip_or_scene: Path, out: Path, quiet: bool) -> Run:
    """Validate the scene and record it, its input hashes and the resolved config in the run folder."""
    scene_file, scene, configs = load_scene(clip_or_scene)
    run = Run(out, quiet=quiet)
    run.root.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(run)
    manifest.data["scene_file"] = str(scene_file.resolve())
    manifest.data["inputs"] = {
        k: {"path": str(p), "sha256": sha256_file(p), "bytes": p.stat().st_size} for k, p in input_files(scene, scene_file).items()
    }
    manifest.data["config"] = {s.name: asdict(getattr(configs, s.name)) for s in STAGES}
    write_json(run.root / Run.SCENE, scene)
    manifest.save()
    return run


def stage_code_hash(spec: StageSpec) -> str:
    """sha256 over the stage's source: its module, or every module of its package."""
    source = Path(inspect.getsourcefile(spec.run))
    files = sorted(source.parent.rglob("*.py")) if source.parent.name != "stages" else [source]
    return fingerprint([sha256_file(f) for f in files])


def stage_fingerprint(manifest: Manifest, spec: StageSpec, config) -> str:
    upstream = {name: manifest.stage(name).get("fingerprint") for name in spec.reads}
    inputs = {k: v["sha256"] for k, v in manifest.data.get("inputs", {}).items()}
    return fingerprint(manifest.data.get("reenact"), stage_code_hash(spec), spec.name, config, inputs, upstream)


def run_stage(run: Run, spec: StageSpec, config, force: bool, report: Report) -> str:
    """Run one stage unless its inputs and config are unchanged; returns 'done' or 'skipped'."""
    manifest = Manifest(run)
    if not manifest.exists:
        manifest.save()
    key = stage_fingerprint(manifest, spec, config)
    previous = manifest.stage(spec.name)
    if not force and previous.get("status") == "done" and previous.get("fingerprint") == key and (run.root / spec.name).is_dir():
        report(f"{spec.name}: unchanged, skipped (use --force to redo)")
        return "skipped"
    manifest.set_stage(spec.name, status="running", fingerprint=key, started_utc=now_utc())
    start = time.perf_counter()
    try:
        with run.writing(spec.name):
            result = spec.run(run, config)
            wall_time_s = time.perf_counter() - start
            stats = {**(asdict(result) if is_dataclass(result) else dict(result or {})), "wall_time_s": wall_time_s}
            run.write_json(spec.name, "stats.json", stats)
    except BaseException as exc:
        shutil.rmtree(run.root / spec.name, ignore_errors=True)  # no stale folder of an older run
        manifest.set_stage(spec.name, status="failed", fingerprint=key, error=str(exc) or type(exc).__name__, finished_utc=now_utc())
        raise
    manifest.set_stage(
        spec.name, status="done", fingerprint=key, config=to_jsonable(config), wall_time_s=wall_time_s, finished_utc=now_utc()
    )
    report(f"{spec.name}: done in {wall_time_s:.2f} s -> {run.root / spec.name}")
    return "done"


def run_pipeline(clip_or_scene: Path, out: Path, until: str | None, force: bool, quiet: bool, report: Report) -> Run:
    run = prepare_run(clip_or_scene, out, quiet)
    manifest = Manifest(run)
    has_video = run.scene().video is not None
    for spec in stages_until(until):
        if spec.needs_video and not has_video:
            manifest.set_stage(spec.name, status="not_applicable", reason="the scene has no video")
            report(f"{spec.name}: not applicable (the scene has no video)")
            continue
        config = stage_config_from(spec.name, manifest.data["config"][spec.name], run.root / Run.MANIFEST)
        run_stage(run, spec, config, force, report)
    return run


def run_one_stage(name: str, run_dir: Path, overrides: dict[str, str], force: bool, quiet: bool, report: Report) -> Run:
    """``reenact stage NAME RUN_DIR``: one stage with the run's recorded config plus ``--set`` overrides."""
    spec = BY_NAME[name]
    run = Run(run_dir, quiet=quiet)
    manifest = Manifest(run)
    recorded = manifest.data.get("config", {}).get(name, {})
    config = stage_config_from(name, recorded, run.root / Run.MANIFEST, overrides)
    if overrides:
        manifest.data.setdefault("config", {})[name] = asdict(config)
        run.root.mkdir(parents=True, exist_ok=True)
        manifest.save()
    run_stage(run, spec, config, force, report)
    return run
