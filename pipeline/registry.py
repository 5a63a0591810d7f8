"""The stage registry: the stages in pipeline order, their configs, and what each one reads."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from stages import ingest, sfm, track
from stages.artifacts import Run
from stages.fuse import stage as fuse
from stages.simulate import stage as simulate


@dataclass(frozen=True)
class StageSpec:
    name: str
    run: Callable[[Run, Any], Any]
    config: type
    reads: tuple[str, ...]
    """Earlier stages whose artifacts this stage may read (their fingerprints are part of its own)."""
    summary: str
    needs_video: bool = False
    """Skipped (not applicable) for a scene without video: fuse then runs on GPS alone."""


STAGES: tuple[StageSpec, ...] = (
    StageSpec("ingest", ingest.run, ingest.IngestConfig, (), "frame table, GPS on video time in ENU, camera"),
    StageSpec("track", track.run, track.TrackConfig, ("ingest",), "KLT feature tracks with forward-backward check", True),
    StageSpec("sfm", sfm.run, sfm.SfmConfig, ("ingest", "track"), "COLMAP structure from motion on keyframes", True),
    StageSpec("fuse", fuse.run, fuse.FuseConfig, ("ingest", "track", "sfm"), "GTSAM smoother of SfM + GPS: metric trajectory"),
    StageSpec("simulate", simulate.run, simulate.SimulateConfig, ("ingest", "fuse"), "MuJoCo replay with the PD servo"),
)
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
