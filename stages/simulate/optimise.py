"""Trajectory optimisation (paper section 4.2, figs. 7-8) and the path library search (4.3, eq. 3).

The servo follows a *target* path; here the target is the input moved by offsets, so that the
car, pushed off by what it cannot do (grip, braking), ends up nearer the input. A vehicle whose
every segment the servo's own run meets is left as it is (:func:`servo_reports`). Else per segment
(:mod:`segment`), in order, each from the state where the previous one ended (``mj_setState``,
never re-simulated from t = 0):

1. the servo alone (no offsets of its own: the target returns to the input from where the
   previous segment's offsets left it): a segment it drives within delta_S (and delta_T at its
   end) is done in one rollout, and nothing of the library can change it (an input a car can
   drive is followed as closely as the servo can);
2. else the path library (eq. 3): the candidates whose start speed, length and start slope pass
   delta_L are rolled out with their parameters, nearest shape first; the first that meets both
   thresholds, or reproduces the best effort it was stored with (a segment beyond the car), is a
   hit;
3. else a Nelder-Mead search over four parameters: the target's lateral offset (m, left of the
   input's heading) at the segment's middle and end, its along-track offset (m) at the end, and
   the grip governor's slack at the end (its threshold over the usable grip, less 1: where the
   car cannot make the curve, whether it slows or keeps its speed and runs wide), from the best
   candidate (or the servo) and a first simplex as large as the error to remove.
   It minimises ``-ln delta_S - ln delta_T`` (:mod:`similarity`; no delta_T after the input's last
   segment) and stops as soon as both thresholds are met, or after ``rollouts_per_segment``;
4. multi-stage (fig. 8): a searched segment still short of the thresholds is searched again
   together with the ``look_back`` searched segments before it, from the state where the first of
   them starts (segments the servo or the library served stay as they are, so a second run on
   the same input meets them again).

The offsets between knots (each segment's start, middle and end) blend by smoothsteps, so a knot
moves the target only between its neighbours: setting a segment's parameters changes nothing
before its start. Every searched segment is stored in the library with its parameters relative
to its start's offsets. A segment that cannot reach delta_S keeps the best curve found (the
closest one the car drove) and is flagged with the limit its input exceeds there
(:mod:`feasibility`), or ``budget`` when the input was within the car's limits.
"""
from __future__ import annotations

import copy
import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Annotated

import numpy as np
from pydantic import Field, NonNegativeInt, PositiveInt
from scipy.optimize import minimize

from stages.config import stage_config
from stages.simulate.feasibility import find_infeasible
from stages.simulate.library import LibraryEntry, PathLibrary
from stages.simulate.segment_shape import shape_of
from stages.simulate.presets import VehiclePreset
from stages.simulate.reference import Reference
from stages.simulate.rollout import Controller, rollout
from stages.simulate.segment import Segment, SegmentationConfig
from stages.simulate.similarity import SegmentErrors, curve_similarity, segment_errors, transition_similarity
from stages.simulate.target import Knots, path_arc_m, target_reference
from stages.simulate.world import World
from stages.trajectory import Trajectory

Threshold = Annotated[float, Field(gt=0, le=1)]
PARAMETERS = ("lateral_mid_m", "lateral_end_m", "along_end_m", "governor_slack_end")
"""A segment's free parameters, in the order of the search vector."""
P = len(PARAMETERS)
HIT_TOLERANCE = 0.01
"""A library candidate that reaches its stored similarities within this reproduces them."""
OPTIMISER_VERSION = 2
"""Part of every library key: entries stored under another parameterisation do not match."""
INITIAL_STEPS = (0.3, 0.3, 0.5, 0.3)
"""The search's first simplex (m, m, m, share) for an error of INITIAL_ERROR_M; scaled up with the
segment's error (at most MAX_STEP_SCALE times)."""
INITIAL_ERROR_M = 0.3
MAX_STEP_SCALE = 10.0
BOUNDS = ((-3.5, 3.5), (-3.5, 3.5), (-15.0, 15.0), (0.0, 3.0))
"""How far a target knot may move: a lane's width sideways, and along the path what a car at
speed covers in about half a second; the governor up to four times the usable grip (a car that
keeps its speed through a curve it cannot make, rather than fall behind)."""


@stage_config
class OptimiseConfig:
    """The trajectory optimisation of paper section 4.2 and its path library (4.3)."""

    enabled: bool = True
    curve_similarity: Threshold = 0.9
    """delta_S: a segment is done when its curve similarity reaches this (0.9: 0.105 m RMS)."""
    transition_similarity: Threshold = 0.9
    """delta_T: ... and its end state's similarity to the input there (0.9: 0.1 m, 3 deg or 5 %)."""
    look_back: NonNegativeInt = 1
    """Searched segments searched again with a later one still short of its thresholds (fig. 8)."""
    rollouts_per_segment: PositiveInt = 80
    """The search's budget per segment (and per window of the multi-stage search)."""
    library: bool = True
    """Look segments up in the path library and store the searched ones."""
    library_path: str | None = None
    """The library's SQLite file (default: $REENACT_LIBRARY, else the user's cache folder). Its
    path and revision are part of the stage's fingerprint (not its bytes: a use is no change)."""
    library_similarity: Threshold = 0.9
    """delta_L1..3 of eq. 3: start speed, length and start slope ratios a candidate must reach."""
    library_candidates: PositiveInt = 3
    """Candidates tried (best shape first) before a search."""
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)


@dataclass(frozen=True)
class SegmentReport:
    """One segment of ``simulate/segments.json``."""

    vehicle: str
    index: int
    t_start_s: float
    t_end_s: float
    start_reason: str
    end_reason: str
    curve_similarity: float
    transition_similarity: float
    errors: SegmentErrors
    rollouts: int
    wall_s: float
    """Wall time the segment's rollouts took (its look-back's included)."""
    library: str
    """``servo`` (the servo alone met the thresholds: no lookup), ``hit`` (a library candidate did),
    ``miss`` (searched, from the best candidate if it beat the servo) or ``off`` (searched, no library)."""
    parameters: dict[str, float]
    limit: str | None
    """Why the segment misses delta_S: the limit its input exceeds, or ``budget``; None if it meets it."""


def piece(traj: Trajectory, seg: Segment) -> Trajectory:
    """The input's samples of one segment (its end sample shared with the next)."""
    return traj.take(slice(seg.start, seg.stop + 1))


def scored(drive: Trajectory, pieces: list[Trajectory]) -> list[tuple[float, float, SegmentErrors]]:
    """(delta_S, delta_T, errors) of a simulated run against each input piece."""
    errors = [segment_errors(drive, target) for target in pieces]
    return [(curve_similarity(e), transition_similarity(e), e) for e in errors]


def joins(i: int, n_segments: int, transition: float, cfg: OptimiseConfig) -> bool:
    """Segment ``i``'s end meets delta_T (the input's last segment has no next one to join)."""
    return i == n_segments - 1 or transition >= cfg.transition_similarity


def meets(last: int, n_segments: int, scores: list, cfg: OptimiseConfig) -> bool:
    """The segments ending with ``last`` meet delta_S, and ``last`` delta_T."""
    return all(s >= cfg.curve_similarity for s, _, _ in scores) and joins(last, n_segments, scores[-1][1], cfg)


def segment_report(vehicle: str, preset: VehiclePreset, traj: Trajectory, segments: list[Segment], i: int, score: tuple,
                   cfg: OptimiseConfig, rollouts: int, wall_s: float, library: str, parameters: np.ndarray) -> SegmentReport:
    """Segment ``i``'s entry of ``segments.json``; one below delta_S names the limit its input exceeds."""
    s, t, e = score
    seg, limit = segments[i], None
    if s < cfg.curve_similarity:
        issues = find_infeasible(piece(traj, seg), preset)
        limit = issues[0].reason if issues else "budget"
    return SegmentReport(
        vehicle=vehicle, index=i, t_start_s=float(traj.t_s[seg.start]), t_end_s=float(traj.t_s[seg.stop]),
        start_reason=seg.start_reason, end_reason=seg.end_reason, curve_similarity=s, transition_similarity=t, errors=e,
        rollouts=rollouts, wall_s=wall_s, library=library, parameters=dict(zip(PARAMETERS, map(float, parameters))), limit=limit,
    )  # fmt: skip


def servo_reports(vehicle: str, preset: VehiclePreset, traj: Trajectory, segments: list[Segment], drive: Trajectory,
                  cfg: OptimiseConfig) -> list[SegmentReport] | None:
    """The segments judged on the servo's own run (the scene's, no rollout of their own): their
    reports when every one meets its thresholds, else None (the vehicle is to be optimised)."""
    scores = scored(drive, [piece(traj, seg) for seg in segments])
    if not all(meets(i, len(segments), [score], cfg) for i, score in enumerate(scores)):
        return None
    return [segment_report(vehicle, preset, traj, segments, i, score, cfg, rollouts=0, wall_s=0.0, library="servo",
                           parameters=np.zeros(P)) for i, score in enumerate(scores)]  # fmt: skip


@dataclass
class _Best:
    cost: float
    params: np.ndarray
    state: np.ndarray


class _Done(Exception):
    """Both thresholds met: the search stops."""


@dataclass
class VehicleOptimiser:
    """The optimisation of one vehicle driven alone in ``world`` (its own world, one vehicle)."""

    world: World
    make_controller: Callable[[World], Controller]
    """world -> Controller: the servo for a world whose reference is a target path."""
    path: Trajectory
    """The lead path the vehicle follows (lead-in, then the input)."""
    traj: Trajectory
    """The input (what the segments are judged against)."""
    cfg: OptimiseConfig
    library: PathLibrary | None = None
    vehicle_key: str = ""
    segments: list[Segment] = field(default_factory=list)
    rollouts: int = 0

    def __post_init__(self):
        self.arc_m = path_arc_m(self.path)
        self.t_bounds = np.array([self.traj.t_s[s.start] for s in self.segments] + [self.traj.t_s[self.segments[-1].stop]])
        bounds_arc = np.interp(self.t_bounds, self.path.t_s, self.arc_m)
        mids = (bounds_arc[:-1] + bounds_arc[1:]) / 2
        arc = np.empty(2 * len(self.segments) + 1)
        arc[0::2], arc[1::2] = bounds_arc, mids
        self.knots = Knots.zeros(arc)

    def _world_for(self, knots: Knots) -> World:
        """A shallow copy of the world whose vehicle follows the target path of ``knots``."""
        v = self.world.vehicles[0]
        world = copy.copy(self.world)
        reference = target_reference(self.path, self.arc_m, knots, v.preset.wheelbase_m, self.world.dt_s)
        world.vehicles = (replace(v, reference=reference),)
        return world

    def _evaluate(self, first: int, last: int, state: np.ndarray, knots: Knots) -> tuple[float, np.ndarray, list]:
        """Segments ``first..last`` rolled out from ``state`` (at segment ``first``'s start)."""
        world = self._world_for(knots)
        run = rollout(world, state, [self.make_controller(world)], float(self.t_bounds[last + 1]), "hold")
        self.rollouts += 1
        scores = scored(run.drives[0], [self._input(i) for i in range(first, last + 1)])
        cost = sum(-np.log(max(s, 1e-300)) for s, _, _ in scores)
        if last < len(self.segments) - 1:  # the input's last segment has no next one to join
            cost += -np.log(max(scores[-1][1], 1e-300))
        if run.diverged or not np.isfinite(cost):
            cost = np.inf
        return cost, run.state, scores

    def _input(self, i: int) -> Trajectory:
        return piece(self.traj, self.segments[i])

    def _joins(self, i: int, transition: float) -> bool:
        return joins(i, len(self.segments), transition, self.cfg)

    def _meets(self, last: int, scores: list) -> bool:
        return meets(last, len(self.segments), scores, self.cfg)

    def _search(self, first: int, last: int, state: np.ndarray, x0: np.ndarray) -> tuple[_Best, list]:
        """Nelder-Mead over the parameters of segments ``first..last`` from ``x0``."""
        n = last - first + 1
        best: list = [None, None]

        def objective(x: np.ndarray) -> float:
            knots = copy.deepcopy(self.knots)
            for j in range(n):
                knots.set(first + j, x[P * j : P * (j + 1)])
            cost, end_state, scores = self._evaluate(first, last, state, knots)
            if best[0] is None or cost < best[0].cost:
                best[0], best[1] = _Best(cost, x.copy(), end_state), scores
            if self._meets(last, scores):
                raise _Done
            return cost

        budget = self.cfg.rollouts_per_segment
        try:
            if objective(x0) < np.inf:
                # the first simplex as large as the error it has to remove (an overshoot of metres needs metres)
                worst_m = max(e.max_m for _, _, e in best[1])
                steps = np.tile(INITIAL_STEPS, n) * np.clip(worst_m / INITIAL_ERROR_M, 1.0, MAX_STEP_SCALE)
                simplex = np.vstack([x0, x0 + np.diag(steps)])
                minimize(objective, x0, method="Nelder-Mead", bounds=BOUNDS * n,
                         options={"maxfev": budget - 1, "initial_simplex": simplex, "xatol": 0.01, "fatol": 1e-4})  # fmt: skip
        except _Done:
            pass
        return best[0], best[1]

    def _reproduces(self, entry: LibraryEntry, scores: list) -> bool:
        """A candidate's outcome is as good as what the search stored it with: the thresholds
        met, or, on a segment beyond the car, the same best effort (within HIT_TOLERANCE)."""
        s, t, _ = scores[-1]
        stored_t = entry.params.get("transition_similarity", 1.0)
        return s >= min(self.cfg.curve_similarity, entry.similarity) - HIT_TOLERANCE and (
            self._joins(len(self.segments) - 1, t) or t >= min(self.cfg.transition_similarity, stored_t) - HIT_TOLERANCE
        )

    def _from_library(self, i: int, baseline: tuple) -> tuple[str, tuple]:
        """eq. 3's candidates tried in turn, nearest shape first: ``hit`` and its outcome, or
        ``miss`` and the best outcome seen (the servo's ``baseline`` included) to seed the search."""
        best = baseline
        if self.library is None:
            return "off", best
        seg = self._input(i)
        shape = shape_of(seg.t_s, seg.x, seg.y, seg.speed)
        delta = (self.cfg.library_similarity,) * 3
        for entry in self.library.candidates(self.vehicle_key, shape, delta, limit=self.cfg.library_candidates):
            outcome = self._try(i, self.knots.absolute(i, np.array([entry.params[k] for k in PARAMETERS])))
            if self._meets(i, outcome[1]) or self._reproduces(entry, outcome[1]):
                self.library.record_hit(entry.id)
                return "hit", outcome
            if outcome[0].cost < best[0].cost:
                best = outcome
        return "miss", best

    def _try(self, i: int, params: np.ndarray) -> tuple[_Best, list]:
        """Segment ``i`` alone with ``params``, from its start state."""
        knots = copy.deepcopy(self.knots)
        knots.set(i, params)
        cost, end_state, scores = self._evaluate(i, i, self.states[i], knots)
        return _Best(cost, params, end_state), scores

    def run(self, state: np.ndarray) -> list[SegmentReport]:
        """Every segment in order from the world state ``state`` (at the first segment's start):
        the servo alone first; where it falls short, the library, then the search."""
        n = len(self.segments)
        self.states, self.scores = [state] + [None] * n, [None] * n
        rollouts, wall_s, sources, searched = [0] * n, [0.0] * n, ["servo"] * n, set()
        for i in range(n):
            before, started = self.rollouts, time.perf_counter()
            outcome = self._try(i, self.knots.of(i))
            if not self._meets(i, outcome[1]):
                sources[i], outcome = self._from_library(i, outcome)
                if sources[i] != "hit":
                    outcome = self._search(i, i, self.states[i], outcome[0].params)
                    searched.add(i)
            self._accept(i, *outcome)
            if sources[i] not in ("servo", "hit") and not self._meets(i, self.scores[i : i + 1]):
                first = i
                while first > max(0, i - self.cfg.look_back) and sources[first - 1] not in ("servo", "hit"):
                    first -= 1  # a segment the servo or the library served stays as it was: a re-run meets it again
                x0 = np.concatenate([self.knots.of(j) for j in range(first, i + 1)])
                if first < i:
                    self._accept(first, *self._search(first, i, self.states[first], x0))  # never worse: x0 is its first try
                    self._replay(first, i)
                    searched.update(range(first, i + 1))
            rollouts[i], wall_s[i] = self.rollouts - before, time.perf_counter() - started
        if self.library is not None and searched:
            seen = self._as_looked_up()
            for i in sorted(searched):
                seg, (s, t, _) = self._input(i), seen[i]
                params = {**dict(zip(PARAMETERS, map(float, self.knots.relative(i)))), "transition_similarity": t}
                self.library.add(self.vehicle_key, shape_of(seg.t_s, seg.x, seg.y, seg.speed), params, s)
        return [self._report(i, rollouts[i], wall_s[i], sources[i]) for i in range(n)]

    def _as_looked_up(self) -> list:
        """Each segment's scores as a later run that looks it up sees them: rolled out alone from
        where the segments before it leave the car, no later segment's offsets set (the servo
        looks a little past a segment's end, so a window's search scored it otherwise)."""
        knots, state, seen = Knots.zeros(self.knots.arc_m), self.states[0], []
        for i in range(len(self.segments)):
            knots.set(i, self.knots.of(i))
            _, state, scores = self._evaluate(i, i, state, knots)
            seen.append(scores[0])
        return seen

    def _accept(self, first: int, best: _Best, scores: list) -> None:
        """The search's best for segments ``first..`` into the knots, scores and end state."""
        last = first + len(scores) - 1
        for j in range(first, last + 1):
            self.knots.set(j, best.params[P * (j - first) : P * (j - first + 1)])
            self.scores[j] = scores[j - first]
        self.states[last + 1] = best.state

    def _replay(self, first: int, last: int) -> None:
        """The start states of segments ``first+1..last`` under the current knots (a window's
        search rolled out only through its end)."""
        for j in range(first, last):
            self.states[j + 1] = self._evaluate(j, j, self.states[j], self.knots)[1]

    def _report(self, i: int, rollouts: int, wall_s: float, source: str) -> SegmentReport:
        v = self.world.vehicles[0]
        return segment_report(v.name, v.preset, self.traj, self.segments, i, self.scores[i], self.cfg,
                              rollouts=rollouts, wall_s=wall_s, library=source, parameters=self.knots.of(i))  # fmt: skip

    def target(self) -> Reference:
        """What the vehicle follows once optimised: the lead path moved by every segment's offsets."""
        return target_reference(self.path, self.arc_m, self.knots, self.world.vehicles[0].preset.wheelbase_m, self.world.dt_s)


def vehicle_key(preset: VehiclePreset, settings: dict) -> str:
    """What a library entry was simulated with: the preset (friction included) and the
    simulation's settings; entries match only the same key."""
    blob = json.dumps({"preset": asdict(preset), **settings}, sort_keys=True, default=str)
    return f"{preset.name}:{hashlib.sha256(blob.encode()).hexdigest()[:16]}"
