"""Survey anchoring: the GPS bias that no part of a short clip observes, read off the scene's
surveyed obstacles (method notes and measurements: stages/fuse/README.md).

A consumer receiver's error wanders over tens of seconds to minutes, so over a clip of seconds it
is a nearly constant offset that the smoother cannot tell from the road: the fused path carries
it whole (0.7-1.6 m on the sample clips). The scene's obstacles (posts, poles, parked cars) are
surveyed in the scene's own frame, the frame the other vehicles' trajectories are given in. SfM
points on them, placed through the fused trajectory, sit off their outlines by the bias. The
offset that puts the points back is the bias: a robust score (per obstacle, the root of the sum
of a truncated quadratic of its points' distances to its outline) searched on a grid within a
few sigmas of a fix, then refined with a drift, which a permutation test keeps or drops. Only
geometry is used: the obstacles' footprints and heights, not their look.

The fused trajectory is then translated by it, as the graph would place it on fixes with the
bias removed (their robust weights aside). A search whose peak is weak or not distinct (a
separate peak scores nearly as well, e.g. along a row of evenly spaced posts) is not applied,
and the stats and a warning say why.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from stages import geometry
from stages.scene import ObstacleSpec
from stages.sfm_points import placed_in_world

ROAD_CLEARANCE_M = 0.3
"""Points lower than this above the road under the car are road points, which lie beside every
footprint; an obstacle's surface counts from here up."""


@dataclass(frozen=True)
class Landmarks:
    """Obstacle footprints, boxes and upright cylinders, and the distance to their outlines."""

    centre_xy: np.ndarray
    """(k, 2) ENU metres."""
    half_size_xy: np.ndarray
    """(k, 2): a box's half length and width; a cylinder's radius twice."""
    yaw_rad: np.ndarray
    height_m: np.ndarray
    cylinder: np.ndarray

    @classmethod
    def of(cls, obstacles: Sequence[ObstacleSpec]) -> Landmarks:
        return cls(
            np.array([o.position[:2] for o in obstacles], float).reshape(-1, 2),
            np.array([o.size[:2] for o in obstacles], float).reshape(-1, 2) / 2,
            np.radians([o.yaw_deg for o in obstacles]),
            np.array([o.size[2] for o in obstacles], float),
            np.array([o.shape == "cylinder" for o in obstacles], bool),
        )

    def __len__(self) -> int:
        return len(self.height_m)

    def surface_distance_m(self, xy: np.ndarray, landmark: np.ndarray) -> np.ndarray:
        """Horizontal distance of each point ``xy`` (..., n, 2) from the footprint outline of its
        landmark ``landmark`` (n,), inside or out."""
        return self.outline_distance_m(xy - self.centre_xy[landmark], landmark)

    def outline_distance_m(self, rel: np.ndarray, landmark: np.ndarray) -> np.ndarray:
        """:meth:`surface_distance_m` of points ``rel`` given from their landmarks' centres (small
        numbers: the search runs in float32 on them)."""
        cos, sin = np.cos(self.yaw_rad)[landmark].astype(rel.dtype), np.sin(self.yaw_rad)[landmark].astype(rel.dtype)
        half = self.half_size_xy[landmark].astype(rel.dtype)
        qx = np.abs(cos * rel[..., 0] + sin * rel[..., 1]) - half[:, 0]
        qy = np.abs(cos * rel[..., 1] - sin * rel[..., 0]) - half[:, 1]
        box = np.abs(np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0))
        ring = np.abs(np.hypot(rel[..., 0], rel[..., 1]) - half[:, 0])
        return np.where(self.cylinder[landmark], ring, box)


@dataclass(frozen=True)
class Placed:
    """SfM points placed through the fused path: where, how high above the road under the car,
    and when (their nearest keyframe's time)."""

    xy: np.ndarray
    height_m: np.ndarray
    t_s: np.ndarray


@dataclass(frozen=True)
class Search:
    """Settings of the search (FuseConfig's survey_* fields; search_m from the fixes' sigma)."""

    search_m: float
    kernel_m: float
    min_support: float
    distinct_m: float
    max_runner_up: float
    max_drift_m_s: float
    drift_shuffles: int


@dataclass(frozen=True)
class Anchor:
    """The outcome of the search: the fused path's offset from the survey, offset_m + drift_m_s x
    (t - reference_t_s), and its support."""

    status: str
    """'applied', or why not ('off', 'no obstacles', 'no SfM points', 'weak: ...', 'ambiguous: ...')."""
    offset_m: tuple[float, float] = (0.0, 0.0)
    """Fused minus surveyed position (east, north) at reference_t_s."""
    drift_m_s: tuple[float, float] = (0.0, 0.0)
    """How fast the offset changes over the clip (the bias wanders)."""
    reference_t_s: float = 0.0
    """The median time of the points near an obstacle, where the offset is best known."""
    support: float = 0.0
    """Score at the peak: per landmark, the root of its points' weights (1 on the outline, less
    off it), summed."""
    support_at_zero: float = 0.0
    """The same score without the offset."""
    landmarks: int = 0
    """Obstacles with at least one supporting point at the peak."""
    runner_up_ratio: float = 0.0
    """Best other local maximum of a constant offset farther than ``distinct_m`` from the peak,
    over the peak's score, both above the median score of the searched offsets."""
    drift_gain: float = 0.0
    """How much the drift raised the score ..."""
    drift_null_gain: float = 0.0
    """... and the most it raised it with the points' times shuffled (drift kept only above it)."""

    @property
    def applied(self) -> bool:
        return self.status == "applied"

    def at(self, t_s: np.ndarray) -> np.ndarray:
        """(n, 2) offset at times ``t_s``: what to subtract from the fused path."""
        return np.asarray(self.offset_m) + np.outer(np.asarray(t_s) - self.reference_t_s, self.drift_m_s)


def candidate_pairs(landmarks: Landmarks, points: Placed, reach_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(point, landmark) index pairs where the point is within ``reach_m`` of the landmark's
    outline and within its height (above the road's clearance): the only pairs any searched
    offset can bring together."""
    height = points.height_m[:, None]
    tall = (height >= ROAD_CLEARANCE_M) & (height <= landmarks.height_m[None, :] + ROAD_CLEARANCE_M)
    bound = np.linalg.norm(landmarks.half_size_xy, axis=1)[None, :] + reach_m
    close = np.linalg.norm(points.xy[:, None, :] - landmarks.centre_xy[None, :, :], axis=-1) <= bound
    return np.nonzero(tall & close)


def landmark_indicator(landmark: np.ndarray, count: int) -> np.ndarray:
    """(pairs, landmarks) float32 matrix: 1 where a pair is of that landmark."""
    indicator = np.zeros((len(landmark), count), np.float32)
    indicator[np.arange(len(landmark)), landmark] = 1.0
    return indicator


def scores(landmarks: Landmarks, points: Placed, pairs: tuple[np.ndarray, np.ndarray], offsets_m: np.ndarray,
           drifts_m_s: np.ndarray, reference_t_s: float, kernel_m: float) -> np.ndarray:
    """Score of each candidate (offset, drift), (s, 2) each: over landmarks, the square root of
    the sum over their points of 1 - (d / kernel)^2 (0 beyond), d the distance of the corrected
    point from the landmark's outline. The root because points on one landmark are not
    independent: KLT re-seeding triangulates one corner several times (curvy_road: five points
    at one height of one pole carried a wrong offset to a near tie with the right one), and a
    parked car's face is one constraint however many corners it has."""
    point, landmark = pairs
    rel = (points.xy[point] - landmarks.centre_xy[landmark]).astype(np.float32)
    dt = (points.t_s[point] - reference_t_s).astype(np.float32)
    corrected = rel[None] - offsets_m[:, None, :].astype(np.float32) - drifts_m_s[:, None, :].astype(np.float32) * dt[None, :, None]
    d = landmarks.outline_distance_m(corrected, landmark)  # (candidates, pairs)
    weight = np.clip(1 - (d / np.float32(kernel_m)) ** 2, 0, None)
    return np.sqrt(weight @ landmark_indicator(landmark, len(landmarks))).sum(axis=1)


def chunked_scores(landmarks, points, pairs, offsets_m, drifts_m_s, reference_t_s, kernel_m, chunk_elements=1_000_000):
    """:func:`scores` in chunks that bound the (candidates x pairs) arrays."""
    size = max(1, chunk_elements // max(len(pairs[0]), 1))
    return np.concatenate([scores(landmarks, points, pairs, offsets_m[i : i + size], drifts_m_s[i : i + size], reference_t_s, kernel_m)
                           for i in range(0, len(offsets_m), size)])  # fmt: skip


def held_landmarks(landmarks, points, pairs, offset_m, drift_m_s, reference_t_s, kernel_m) -> int:
    """How many landmarks hold a corrected point within the kernel of their outline."""
    point, landmark = pairs
    corrected = points.xy[point] - offset_m - np.outer(points.t_s[point] - reference_t_s, drift_m_s)
    return len(np.unique(landmark[landmarks.surface_distance_m(corrected, landmark) < kernel_m]))


def best_candidate(landmarks, points, pairs, offset_m, offset_radius_m, drift_radius_m_s, reference_t_s, kernel_m, steps=5):
    """The best (offset, drift) on a grid of ``steps`` per half-axis around ``offset_m`` and no
    drift, then again on a grid a ``steps``-th as wide around that: two small 4-D grids, not one
    fine one. Returns the offset, drift and score."""
    offset, drift = np.asarray(offset_m, float), np.zeros(2)
    for _ in range(2):
        offsets, drifts = grid(offset_radius_m, offset_radius_m / steps, offset), grid(drift_radius_m_s, drift_radius_m_s / steps, drift)
        offsets, drifts = np.repeat(offsets, len(drifts), axis=0), np.tile(drifts, (len(offsets), 1))
        score = chunked_scores(landmarks, points, pairs, offsets, drifts, reference_t_s, kernel_m)
        best = int(np.argmax(score))
        offset, drift = offsets[best], drifts[best]
        offset_radius_m, drift_radius_m_s = offset_radius_m / steps, drift_radius_m_s / steps
    return offset, drift, float(score[best])


def local_maxima(score: np.ndarray) -> np.ndarray:
    """Cells of a square :func:`grid`'s scores (flat) that no neighbour exceeds: separate peaks,
    not the flank of one (SfM depth noise smears a peak along the line of sight)."""
    from scipy.ndimage import maximum_filter

    side = int(round(np.sqrt(len(score))))
    square = score.reshape(side, side)
    return ((maximum_filter(square, size=3, mode="constant", cval=-np.inf) == square) & (square > 0)).ravel()


def grid(radius: float, step: float, centre: np.ndarray = np.zeros(2)) -> np.ndarray:
    """A square grid of 2-vectors within +-radius of ``centre``, flattened row by row (the
    centre alone for a radius of 0)."""
    axis = np.arange(-radius, radius + step / 2, step) if radius > 0 else np.zeros(1)
    return centre + np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)


def anchor(landmarks: Landmarks, points: Placed, search: Search) -> Anchor:
    """The offset and drift of the points from the landmarks' outlines: a constant offset within
    ``search_m`` on a grid of half the kernel (its rivals judge the peak), then offset and drift
    together within one kernel of it and ``max_drift_m_s`` (:func:`refine`)."""
    if not len(landmarks):
        return Anchor("no obstacles")
    pairs = candidate_pairs(landmarks, points, search.search_m + search.kernel_m)
    if not len(pairs[0]):
        return Anchor("no SfM points near an obstacle")
    kernel, reference_t_s = search.kernel_m, float(np.median(points.t_s[pairs[0]]))
    coarse = grid(search.search_m, kernel / 2)
    coarse_score = chunked_scores(landmarks, points, pairs, coarse, np.zeros_like(coarse), reference_t_s, kernel)
    peak = coarse[np.argmax(coarse_score)]
    offset, drift, support, gain, null_gain = refine(landmarks, points, pairs, peak, search, reference_t_s)
    rivals = local_maxima(coarse_score) & (np.linalg.norm(coarse - peak, axis=1) > search.distinct_m)
    background = float(np.median(coarse_score))  # points near long walls score at most offsets
    runner_up = (coarse_score[rivals].max() - background) / (coarse_score.max() - background) if rivals.any() and coarse_score.max() > background else 0.0
    at_zero = float(scores(landmarks, points, pairs, np.zeros((1, 2)), np.zeros((1, 2)), reference_t_s, kernel)[0])
    status = (
        f"weak: support {support:.1f} on the obstacles' outlines (< {search.min_support:g})" if support < search.min_support
        else f"ambiguous: a separate peak over {search.distinct_m:g} m away scores {runner_up:.2f} of it (> {search.max_runner_up:g})"
        if runner_up > search.max_runner_up
        else "applied"
    )  # fmt: skip
    held = held_landmarks(landmarks, points, pairs, offset, drift, reference_t_s, kernel)
    return Anchor(status, (float(offset[0]), float(offset[1])), (float(drift[0]), float(drift[1])), reference_t_s,
                  support, at_zero, held, float(runner_up), gain, null_gain)  # fmt: skip


def refine(landmarks: Landmarks, points: Placed, pairs, peak: np.ndarray, search: Search, reference_t_s: float):
    """Offset and drift around the constant peak (:func:`best_candidate`). The drift is kept only
    when it raises the score by more than it does for the same points with their times shuffled,
    every one of search.drift_shuffles times (a fixed seed; 19: p < 0.05): two free parameters
    always raise a score, and on a weak fit they raise it as much whatever the times. Returns
    offset, drift, score, the drift's gain and the best shuffled gain."""
    point, landmark = pairs
    kernel = search.kernel_m
    reach = 2.5 * kernel + search.max_drift_m_s * np.abs(points.t_s[point] - reference_t_s)  # the refinement's reach
    near = landmarks.surface_distance_m(points.xy[point] - peak, landmark) <= reach
    pairs = (point[near], landmark[near])
    offset, _, constant = best_candidate(landmarks, points, pairs, peak, kernel, 0.0, reference_t_s, kernel)
    if search.max_drift_m_s == 0 or search.drift_shuffles == 0:
        return offset, np.zeros(2), constant, 0.0, 0.0
    def drift_gain(t_s: np.ndarray) -> float:  # on grids of 3 steps: the test is run many times
        return best_candidate(landmarks, replace(points, t_s=t_s), pairs, peak, kernel, search.max_drift_m_s, reference_t_s, kernel, 3)[2] - constant

    rng, seen = np.random.default_rng(0), np.unique(pairs[0])
    gain, null_gain = drift_gain(points.t_s), -np.inf
    for _ in range(search.drift_shuffles):
        t_s = points.t_s.copy()
        t_s[seen] = rng.permutation(t_s[seen])
        null_gain = max(null_gain, drift_gain(t_s))
    if gain <= null_gain:
        return offset, np.zeros(2), constant, float(gain), float(null_gain)
    moved, drift, drifting = best_candidate(landmarks, points, pairs, peak, kernel, search.max_drift_m_s, reference_t_s, kernel)
    return moved, drift, drifting, float(gain), float(null_gain)


def placed_points(models, rig, t_s: np.ndarray, world_from_vehicle: np.ndarray) -> Placed:
    """Every model's points placed through the fused poses (``world_from_vehicle`` at ``t_s``)."""
    xy, height, seen_t_s = [np.zeros((0, 2))], [np.zeros(0)], [np.zeros(0)]
    for metric in models:
        model = metric.model
        vehicle = geometry.interpolate_poses(t_s, world_from_vehicle, model.t_s)
        world, _, nearest = placed_in_world(model.points, model.world_from_cam, vehicle @ rig.vehicle_from_cam)
        xy.append(world[:, :2])
        height.append(world[:, 2] - vehicle[nearest, 2, 3])
        seen_t_s.append(model.t_s[nearest])
    return Placed(np.concatenate(xy), np.concatenate(height), np.concatenate(seen_t_s))


def survey_anchor(obstacles: Sequence[ObstacleSpec], models, rig, t_s: np.ndarray, world_from_vehicle: np.ndarray,
                  search: Search) -> Anchor:
    """The fused path's offset from the survey, from every model's points."""
    if not models:
        return Anchor("no SfM points")
    return anchor(Landmarks.of(obstacles), placed_points(models, rig, t_s, world_from_vehicle), search)
