"""What eq. 3 of the paper (section 4.3) compares of a trajectory segment: its start state and
its shape, and the test itself.

Definitions (the paper leaves them open):

- v: the speed at the segment's first sample P_s (m/s).
- L: the segment's arc length, the sum of its sample-to-sample distances (m).
- θ: the signed angle from the start tangent to the chord P_s -> P_e (rad, counter-clockwise
  positive, in (-π, π]); a left-turning arc of angle φ has θ = φ/2. The start tangent is the
  slope at P_s of a quadratic fitted to the first TANGENT_ARC_FRACTION of the path.
- shape: the path resampled at SHAPE_POINTS equal arc-length steps, in the segment's own start
  frame (P_s at the origin, the start tangent along +x); stored as float32.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SHAPE_POINTS = 32
TANGENT_ARC_FRACTION = 0.05
"""The start tangent is fitted over the first 5 % of the arc (at least three samples): a few
samples steady it against a noisy one, and a quadratic follows the bend within so short a reach."""
Delta = tuple[float, float, float]
DELTA_L: Delta = (0.9, 0.9, 0.9)
"""δ_L1..3 of eq. 3, the paper's values."""
STRAIGHT_BAND_RAD = math.radians(1.0)
"""Two segments whose start slopes are both within ±1° are both straight and pass eq. 3's θ test
whatever their ratio (the ratio of two near-zero angles is noise, and their signs are too)."""


@dataclass(frozen=True, eq=False)
class SegmentShape:
    """What eq. 3 compares of a segment (v, L, θ) and the shape the candidates are ranked by."""

    start_speed_m_s: float
    length_m: float
    start_slope_rad: float
    points_xy_m: np.ndarray = field(repr=False)
    """(SHAPE_POINTS, 2): the path at equal arc-length steps in its start frame."""
    duration_s: float
    end_speed_m_s: float



# -- shapes -----------------------------------------------------------------------------------
def shape_of(t_s, x, y, speed) -> SegmentShape:
    """A piece of trajectory (samples from P_s to P_e) as eq. 3's start state and its shape."""
    t_s, x, y, speed = (np.asarray(a, dtype=float) for a in (t_s, x, y, speed))
    _check_piece(t_s, x, y, speed)
    arc_m = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    length_m = float(arc_m[-1])
    if not length_m > 0.0:
        raise ValueError("a segment of zero length has no shape")
    heading_rad = _start_heading_rad(arc_m, x, y)
    local_xy_m = _in_start_frame(x - x[0], y - y[0], heading_rad)
    samples_m = np.linspace(0.0, length_m, SHAPE_POINTS)
    resampled = np.column_stack([np.interp(samples_m, arc_m, local_xy_m[:, i]) for i in (0, 1)])
    chord = local_xy_m[-1]
    return frozen_shape(
        start_speed_m_s=float(speed[0]),
        length_m=length_m,
        start_slope_rad=float(math.atan2(chord[1], chord[0])),
        points_xy_m=resampled,
        duration_s=float(t_s[-1] - t_s[0]),
        end_speed_m_s=float(speed[-1]),
    )


def _check_piece(t_s, x, y, speed) -> None:
    if not (t_s.ndim == 1 and t_s.shape == x.shape == y.shape == speed.shape):
        raise ValueError("t_s, x, y and speed must be 1-D arrays of one length")
    if len(t_s) < 2:
        raise ValueError("a segment needs at least two samples")
    if not all(np.isfinite(a).all() for a in (t_s, x, y, speed)):
        raise ValueError("a segment's samples must be finite")
    if np.any(np.diff(t_s) <= 0):
        raise ValueError("a segment's times must increase")
    if np.any(speed < 0):
        raise ValueError("a segment's speeds are magnitudes (>= 0 m/s)")


def _start_heading_rad(arc_m: np.ndarray, x: np.ndarray, y: np.ndarray) -> float:
    """The start tangent's heading: the slope at P_s of a quadratic in arc length fitted to the
    first TANGENT_ARC_FRACTION of the path (at least three samples). The first step alone is a
    chord, off the tangent by half the turn over one sample spacing (0.9 deg on a quarter
    circle of 50 steps); the fit's curvature term takes that out."""
    window = max(3, int(np.searchsorted(arc_m, TANGENT_ARC_FRACTION * arc_m[-1], side="right")))
    s_m = arc_m[:window]
    degree = min(2, len(s_m) - 1)
    dx = np.polynomial.polynomial.polyfit(s_m, x[:window], degree)[1]
    dy = np.polynomial.polynomial.polyfit(s_m, y[:window], degree)[1]
    return math.atan2(dy, dx)


def _in_start_frame(dx: np.ndarray, dy: np.ndarray, heading_rad: float) -> np.ndarray:
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def frozen_shape(points_xy_m: np.ndarray, **values: float) -> SegmentShape:
    points = np.array(points_xy_m, dtype=float)  # a copy: the shape must not change under its owner
    points.setflags(write=False)
    return SegmentShape(points_xy_m=points, **values)


def shape_distance_m(a: SegmentShape, b: SegmentShape) -> float:
    """RMS distance between two shapes' corresponding resampled points (m): the ranking of the
    candidates eq. 3 lets through, the most similar path first."""
    if a.points_xy_m.shape != b.points_xy_m.shape:
        raise ValueError(f"shapes of {len(a.points_xy_m)} and {len(b.points_xy_m)} points do not compare")
    squared = np.sum((a.points_xy_m - b.points_xy_m) ** 2, axis=1)
    return float(math.sqrt(np.mean(squared)))


# -- eq. 3 ------------------------------------------------------------------------------------
def _ratio(a, b) -> np.ndarray:
    """min/max of eq. 3 for magnitudes, element-wise; two zeros are equal."""
    low, high = np.minimum(a, b), np.maximum(a, b)
    return np.where(high > 0.0, low / np.where(high > 0.0, high, 1.0), 1.0)


def _slopes_match(a_rad, b_rad, delta: float) -> np.ndarray:
    """Eq. 3's θ test for signed slopes: both straight (within STRAIGHT_BAND_RAD), or the same
    sign and a ratio of magnitudes of at least delta (a left bend never matches a right one)."""
    straight = (np.abs(a_rad) < STRAIGHT_BAND_RAD) & (np.abs(b_rad) < STRAIGHT_BAND_RAD)
    same_side = np.asarray(a_rad) * np.asarray(b_rad) > 0.0
    return straight | (same_side & (_ratio(np.abs(a_rad), np.abs(b_rad)) >= delta))


def eq3_mask(query: SegmentShape, speeds_m_s, lengths_m, slopes_rad, delta_l: Delta = DELTA_L) -> np.ndarray:
    """Eq. 3 against many start states at once: True where the min/max ratios of start speed,
    length and start slope with ``query``'s all reach δ_L1..3."""
    d_speed, d_length, d_slope = delta_l
    return (
        (_ratio(query.start_speed_m_s, np.asarray(speeds_m_s, dtype=float)) >= d_speed)
        & (_ratio(query.length_m, np.asarray(lengths_m, dtype=float)) >= d_length)
        & _slopes_match(query.start_slope_rad, np.asarray(slopes_rad, dtype=float), d_slope)
    )


def passes_eq3(a: SegmentShape, b: SegmentShape, delta_l: Delta = DELTA_L) -> bool:
    """Eq. 3 for one pair of segments (symmetric)."""
    return bool(eq3_mask(a, [b.start_speed_m_s], [b.length_m], [b.start_slope_rad], delta_l)[0])


