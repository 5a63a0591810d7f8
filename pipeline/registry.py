"""The stage registry: the stages in pipeline order, their configs, and what each one reads."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from stages import ingest, sfm, track
from stages.artifacts import Run
from stages.compare import stage as compare
from stages.fuse import stage as fuse
from stages.simulate import stage as simulate


@dataclass(frozen=True)
class StageSpec:
    name: str
    run: Callable[[Run, Any], Any]
    config: type
    reads: tuple[str, ...]
    """Earlier stages whose artifacts this stage may read (their fingerprints are part of its own)."""
    inputs: tuple[str, ...]
    """The run's input files this stage reads itself, by their keys in run.json (``vehicles.``
    stands for every vehicle's trajectory); only their sha256 enter its fingerprint."""
    summary: str
    needs_video: bool = False
    """Skipped (not applicable) for a scene without video: fuse then runs on GPS alone."""
    outside: Callable[[Any], dict] | None = None
    """config -> what the result depends on outside the run folder (simulate: the path library's
    file and revision); part of the fingerprint and recorded in run.json."""

    def reads_input(self, key: str) -> bool:
        return any(key == k or (k.endswith(".") and key.startswith(k)) for k in self.inputs)


SCENE = Run.SCENE  # the validated scene record: time offsets, origin, vehicles, presets
STAGES: tuple[StageSpec, ...] = (
    StageSpec("ingest", ingest.run, ingest.IngestConfig, (), (SCENE, "video", "gps", "camera"),
              "frame table, GPS on video time in ENU, camera"),
    StageSpec("track", track.run, track.TrackConfig, ("ingest",), ("video",),
              "KLT feature tracks with forward-backward check", True),
    StageSpec("sfm", sfm.run, sfm.SfmConfig, ("ingest", "track"), ("video",),
              "COLMAP structure from motion on keyframes", True),
    StageSpec("fuse", fuse.run, fuse.FuseConfig, ("ingest", "track", "sfm"), (SCENE,),
              "GTSAM smoother of SfM + GPS: metric trajectory"),
    StageSpec("simulate", simulate.run, simulate.SimulateConfig, ("ingest", "fuse"), (SCENE, "ego.trajectory", "vehicles."),
              "MuJoCo replay with the PD servo", outside=simulate.outside_state),
    StageSpec("compare", compare.run, compare.CompareConfig, ("ingest", "track", "sfm", "fuse", "simulate"), (SCENE, "video", "vehicles."),
              "Rerun recording, real | simulated mp4, report"),
)  # fmt: skip
BY_NAME = {s.name: s for s in STAGES}


def stages_until(until: str | None) -> tuple[StageSpec, ...]:
    """The stages in order up to and including ``until`` (all of them when None)."""
    if until is None:
        return STAGES
    names = [s.name for s in STAGES]
    return STAGES[: names.index(until) + 1]


def downstream_of(name: str) -> tuple[StageSpec, ...]:
    """The stages that read ``name``'s output, directly or through another stage, in order."""
    affected = {name}
    for spec in STAGES:
        if affected.intersection(spec.reads):
            affected.add(spec.name)
    return tuple(s for s in STAGES if s.name in affected and s.name != name)
