"""Running stages on a run folder: one process at a time, skip only what provably has not changed,
never lose a good output.

- **Lock.** A command holds ``<run>/.lock`` while it works; a second ``reenact`` on the same folder
  refuses with one line (:func:`locked_run`).
- **Self-describing outputs.** A stage writes into a hidden staging folder; its last file is
  ``provenance.json`` with the fingerprint the output was made under, and the folder replaces the
  stage's previous one only then (:meth:`stages.artifacts.Run.writing`). A failed, interrupted or
  killed re-run leaves the previous output in place, and a skip decision reads the fingerprint
  from the output itself, so ``run.json`` and the folders cannot disagree about what is there.
- **Fingerprint.** The stage's name and config, the source of every project module it imports
  (:mod:`pipeline.codehash`), the versions of the libraries, the sha256 of the scene record and
  of every input file as it is *now*, and the fingerprints of the outputs it reads.
- **Status** in ``run.json`` per stage: ``done``, ``failed`` (with the error; the previous output,
  if any, is kept), ``stale`` (made from an upstream output that has since changed or whose re-run
  failed), ``not_applicable``. A stage refuses to run on an upstream stage that is not ``done``.
"""
from __future__ import annotations

import logging
import os
import shutil
import time
from contextlib import contextmanager
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import Callable, Iterator

from filelock import FileLock, Timeout

from pipeline.codehash import source_hash
from pipeline.config import load_scene, stage_config_from
from pipeline.manifest import Manifest, fingerprint, now_utc, package_versions, sha256_file
from pipeline.registry import BY_NAME, STAGES, StageSpec, downstream_of, stages_until
from stages.artifacts import Run, read_json, to_jsonable, write_json
from stages.errors import InputError, interruption
from stages.scene import Scene

Report = Callable[[str], None]
log = logging.getLogger("reenact")
PROVENANCE = "provenance.json"
LOCK = ".lock"
LOCK_OWNER = ".lock.owner"


# -- the lock -----------------------------------------------------------------------------------
def _is_foreign_folder(root: Path) -> bool:
    """A folder with files of its own but no run record: a user's folder, not a run's."""
    names = {p.name for p in root.iterdir() if not p.name.startswith(".")} if root.is_dir() else set()
    return bool(names) and not names & {Run.MANIFEST, Run.SCENE}


def _make_run_folder(root: Path) -> None:
    try:
        if root.exists() and not root.is_dir():
            raise InputError(root, "the run folder is a file; choose another --out")
        if _is_foreign_folder(root):
            raise InputError(root, "not a run folder (no run.json) and not empty; choose a new or empty --out")
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(root, f"cannot create the run folder ({exc.strerror or exc})") from None
    if not os.access(root, os.W_OK | os.X_OK):
        raise InputError(root, "the run folder is not writable")


@contextmanager
def locked_run(root: Path, quiet: bool) -> Iterator[Run]:
    """The run folder, held by this process until the block ends (a killed process lets go)."""
    root = Path(root)
    _make_run_folder(root)
    lock = FileLock(root / LOCK)
    try:
        lock.acquire(timeout=0)
    except Timeout:
        try:
            owner = (root / LOCK_OWNER).read_text().strip()
        except OSError:  # its holder has not written it yet, or has just let go
            owner = "another process"
        raise InputError(root, f"in use by another reenact ({owner}); wait for it to end or choose another --out") from None
    try:
        (root / LOCK_OWNER).write_text(f"pid {os.getpid()}, since {now_utc()}\n")
        run = Run(root, quiet=quiet)
        run.recover()
        yield run
    finally:
        (root / LOCK_OWNER).unlink(missing_ok=True)
        lock.release()


# -- fingerprints -------------------------------------------------------------------------------
def input_files(scene: Scene) -> dict[str, Path]:
    files = {"video": scene.video, "gps": scene.gps, "camera": scene.camera, "ego.trajectory": scene.ego.trajectory}
    files.update({f"vehicles.{v.name}.trajectory": v.trajectory for v in scene.vehicles})
    return {k: v for k, v in files.items() if v is not None}


def hash_inputs(run: Run) -> dict[str, dict]:
    """sha256 of the scene record and of every file it names, read now (a file edited since the
    run began is seen); a file that has gone missing is an input error naming it."""
    scene = run.scene()
    hashed = {Run.SCENE: run.root / Run.SCENE, **input_files(scene)}
    found = {}
    for key, path in hashed.items():
        if not Path(path).is_file():
            raise InputError(path, f"input '{key}' of this run no longer exists")
        found[key] = {"path": str(path), "sha256": sha256_file(path), "bytes": Path(path).stat().st_size}
    return found


def output_files(folder: Path) -> dict[str, str]:
    """sha256 of every file of a stage's output folder but its provenance, by relative path."""
    files = sorted(p for p in folder.rglob("*") if p.is_file() and p.name != PROVENANCE)
    return {str(p.relative_to(folder)): sha256_file(p) for p in files}


def provenance(run: Run, name: str) -> dict | None:
    """What a stage's output on disk was made from, or None when there is no complete output:
    none written, or a file of it changed or gone since (then it is made again, never served)."""
    folder = run.root / name
    try:
        record = read_json(folder / PROVENANCE)
        if isinstance(record.get("fingerprint"), str) and output_files(folder) == record.get("files"):
            return record
    except (OSError, ValueError, AttributeError):
        pass
    return None


def upstream_fingerprints(run: Run, spec: StageSpec) -> dict[str, str | None]:
    return {name: (provenance(run, name) or {}).get("fingerprint") for name in spec.reads}


def config_files(config) -> dict[str, str]:
    """sha256 of every file a config names (simulate's ``trajectory``), nested configs included:
    the file's content, not only its name, decides whether an output is current."""
    found = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if isinstance(value, Path):
            if not value.is_file():
                raise InputError(value, f"setting '{f.name}': no such file")
            found[f.name] = sha256_file(value)
        elif is_dataclass(value):
            found.update({f"{f.name}.{k}": v for k, v in config_files(value).items()})
    return found


def stage_fingerprint(run: Run, manifest: Manifest, spec: StageSpec, config) -> str:
    """The stage's code, libraries, config (and the files it names), the scene inputs it reads
    (``StageSpec.inputs``) and the outputs of the stages it reads."""
    inputs = {k: v["sha256"] for k, v in manifest.data["inputs"].items() if spec.reads_input(k)}
    return fingerprint(
        package_versions(), source_hash(spec.run), spec.name, config, config_files(config), inputs,
        upstream_fingerprints(run, spec), outside_state(spec, config),
    )  # fmt: skip


def outside_state(spec: StageSpec, config) -> dict:
    return spec.outside(config) if spec.outside else {}


# -- statuses -----------------------------------------------------------------------------------
def _applies(run: Run, spec: StageSpec) -> bool:
    return not (spec.needs_video and run.scene().video is None)


def _blocking_upstream(run: Run, manifest: Manifest, spec: StageSpec) -> str | None:
    """Why the stages ``spec`` reads, directly or not, do not make a sound input, or None. Decided
    from the outputs on disk (each must exist, and be made from the outputs its own upstream
    stages have now), and from run.json only for a re-run that failed."""
    for up in (BY_NAME[name] for name in spec.reads):
        if not _applies(run, up):
            continue
        record, output = manifest.stage(up.name), provenance(run, up.name)
        if record.get("status") == "failed":
            return f"stage '{up.name}' failed on its last run ({record.get('error')}); re-run it before '{spec.name}'"
        if output is None:
            return f"stage '{up.name}' has no complete output (never run, or changed since); run it before '{spec.name}'"
        made_from, now = output.get("upstream") or {}, upstream_fingerprints(run, up)
        changed = [name for name in up.reads if made_from.get(name) != now[name]]
        if changed:
            return f"stage '{up.name}' is stale (made from an earlier output of {', '.join(changed)}); re-run it before '{spec.name}'"
        deeper = _blocking_upstream(run, manifest, up)
        if deeper:
            return deeper
    return None


def _mark_downstream_stale(run: Run, manifest: Manifest, name: str, reason: str) -> None:
    """For the reader of run.json: the later stages whose outputs no longer follow from this one's."""
    for spec in downstream_of(name):
        record = manifest.stage(spec.name)
        if record.get("status") in ("done", "stale"):
            manifest.set_stage(spec.name, **{**record, "status": "stale", "reason": reason})


def _summary(record: dict) -> dict:
    """What run.json repeats of an output's provenance."""
    summary = {k: record.get(k) for k in ("fingerprint", "config", "upstream", "wall_time_s", "finished_utc")}
    return {**summary, **({"outside": record["outside"]} if record.get("outside") else {})}


def _describe(exc: BaseException) -> str:
    return str(exc) or type(exc).__name__


# -- running ------------------------------------------------------------------------------------
def run_stage(run: Run, spec: StageSpec, config, force: bool, report: Report, manifest: Manifest | None = None) -> str:
    """Run one stage unless its output on disk was made from exactly these inputs, code and
    config; returns 'done' or 'skipped'. The caller holds the run folder's lock."""
    manifest = manifest or Manifest(run)
    if not manifest.data.get("inputs"):
        manifest.data["inputs"] = hash_inputs(run)
    blocked = _blocking_upstream(run, manifest, spec)
    if blocked:
        raise InputError(run.root / Run.MANIFEST, blocked)
    outside = outside_state(spec, config)  # read before the stage changes it (a library it grows)
    key = stage_fingerprint(run, manifest, spec, config)
    output = provenance(run, spec.name)
    if not force and output is not None and output["fingerprint"] == key:
        manifest.set_stage(spec.name, status="done", **_summary(output))
        report(f"{spec.name}: unchanged, skipped (use --force to redo)")
        return "skipped"
    kept = {"previous_output": _summary(output)} if output else {}
    manifest.set_stage(spec.name, status="running", pid=os.getpid(), started_utc=now_utc(), **kept)
    start = time.perf_counter()
    try:
        with run.writing(spec.name):
            result = spec.run(run, config)
            wall_time_s = time.perf_counter() - start
            stats = {**(asdict(result) if is_dataclass(result) else dict(result or {})), "wall_time_s": wall_time_s}
            run.write_json(spec.name, "stats.json", stats)
            record = {
                "fingerprint": key, "config": to_jsonable(config), "upstream": upstream_fingerprints(run, spec), "outside": outside,
                "inputs": manifest.data["inputs"], "wall_time_s": wall_time_s, "finished_utc": now_utc(),
                "files": output_files(run.dir(spec.name)),
            }  # fmt: skip
            run.write_json(spec.name, PROVENANCE, record)  # last: it marks the output complete
    except BaseException as caught:
        exc = interruption(caught) or caught
        manifest.set_stage(
            spec.name, status="failed", error=_describe(exc), failed_utc=now_utc(), attempted_config=to_jsonable(config), **kept
        )
        _mark_downstream_stale(run, manifest, spec.name, f"'{spec.name}' failed on its last run; made from its previous output")
        if isinstance(exc, OSError):  # a full disk, a file that cannot be read or written
            where = exc.filename or run.root / spec.name
            raise InputError(where, f"stage '{spec.name}' stopped: {exc.strerror or exc}; its previous output is kept") from None
        raise exc
    manifest.set_stage(spec.name, status="done", **_summary(record))
    if output is None or output["fingerprint"] != key:  # a forced re-run of the same inputs changes nothing downstream
        _mark_downstream_stale(run, manifest, spec.name, f"made from an earlier output of '{spec.name}'")
    report(f"{spec.name}: done in {wall_time_s:.2f} s -> {run.root / spec.name}")
    for warning in stats.get("warnings", []):  # what changes the result is said, not only recorded
        log.warning("%s: warning: %s", spec.name, warning)
    return "done"


def prepare_run(clip_or_scene: Path, out: Path, quiet: bool) -> Run:
    """Validate the scene and record it, its input hashes and the resolved config in the run
    folder (not locked: for a folder this process owns, like the benchmark's)."""
    scene_file, scene, configs = load_scene(clip_or_scene)
    run = Run(out, quiet=quiet)
    _make_run_folder(run.root)
    _record_scene(run, Manifest(run), scene_file, scene, configs, lambda line: None)
    return run


def _record_scene(run: Run, manifest: Manifest, scene_file: Path, scene: Scene, configs, report: Report) -> None:
    write_json(run.root / Run.SCENE, scene)
    manifest.data["scene_file"] = str(scene_file.resolve())
    manifest.data["inputs"] = hash_inputs(run)
    config = {s.name: to_jsonable(getattr(configs, s.name)) for s in STAGES}
    for name, recorded in manifest.data.get("config", {}).items():
        changed = sorted(k for k in config.get(name, {}) if isinstance(recorded, dict) and k in recorded and recorded[k] != config[name][k])
        if changed:  # e.g. a 'reenact stage --set' the scene file does not have
            report(f"{name}: {scene_file.name} sets {', '.join(changed)} unlike run.json; the scene file's settings apply")
    manifest.data["config"] = config
    manifest.save()


def run_pipeline(clip_or_scene: Path, out: Path, until: str | None, force: bool, quiet: bool, report: Report) -> Run:
    scene_file, scene, configs = load_scene(clip_or_scene)
    with locked_run(out, quiet) as run:
        manifest = Manifest(run, report)
        _record_scene(run, manifest, scene_file, scene, configs, report)
        for spec in stages_until(until):
            if not _applies(run, spec):
                _set_not_applicable(run, manifest, spec, report)
                continue
            config = stage_config_from(spec.name, manifest.data["config"][spec.name], run.root / Run.MANIFEST)
            run_stage(run, spec, config, force, report, manifest)
    return run


def _set_not_applicable(run: Run, manifest: Manifest, spec: StageSpec, report: Report) -> None:
    """A stage the scene has no input for; an output of it made for an earlier scene (with a
    video) is removed, so that no later stage reads it."""
    if (run.root / spec.name).exists():
        shutil.rmtree(run.root / spec.name)
        report(f"{spec.name}: removed its output of an earlier scene with a video")
    manifest.set_stage(spec.name, status="not_applicable", reason="the scene has no video")
    report(f"{spec.name}: not applicable (the scene has no video)")


def run_one_stage(name: str, run_dir: Path, overrides: dict[str, str], force: bool, quiet: bool, report: Report) -> Run:
    """``reenact stage NAME RUN_DIR``: one stage with the run's recorded config plus ``--set``
    overrides, which are recorded in ``run.json`` only when the stage succeeds."""
    spec = BY_NAME[name]
    run_dir = Path(run_dir)
    if not (run_dir / Run.SCENE).is_file():
        raise InputError(run_dir / Run.SCENE, "missing; start the run with 'reenact run CLIP_OR_SCENE'")
    with locked_run(run_dir, quiet) as run:
        if not _applies(run, spec):
            raise InputError(run.root / Run.SCENE, f"the scene has no video: stage '{name}' does not apply")
        manifest = Manifest(run, report)
        manifest.data["inputs"] = hash_inputs(run)
        recorded = manifest.data.get("config", {}).get(name) or (provenance(run, name) or {}).get("config", {})
        config = stage_config_from(name, recorded, run.root / Run.MANIFEST, overrides)
        run_stage(run, spec, config, force, report, manifest)
        manifest.data.setdefault("config", {})[name] = to_jsonable(config)
        manifest.save()
    return run
