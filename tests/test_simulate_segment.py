"""Segmentation of the input at its curvature extrema and inflections (paper fig. 6), with a
minimum length and a maximum duration, on clean, noisy and standing paths and the sample clips."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stages.simulate import synthetic
from stages.simulate.segment import SegmentationConfig, Segment, arc_length_m, curvature_per_m, segment
from stages.trajectory import Trajectory, from_positions

CFG = SegmentationConfig()
SAMPLE_VIDEOS = Path(__file__).resolve().parents[1] / "sample_videos"
CLIPS = sorted(p.parent for p in SAMPLE_VIDEOS.glob("*/ground_truth.csv"))

WAVELENGTH_M = 100.0
AMPLITUDE_M = 3.0


def sinusoid(rate_hz: float = 30.0, speed_m_s: float = 15.0, length_m: float = 300.0) -> tuple[Trajectory, np.ndarray]:
    """y = A sin(2πx/λ) at constant speed along x, and its x per sample."""
    x = np.arange(0.0, length_m, speed_m_s / rate_hz)
    return from_positions(x / speed_m_s, x, AMPLITUDE_M * np.sin(2 * np.pi * x / WAVELENGTH_M)), x


def with_noise(traj: Trajectory, sigma_m: float, seed: int, keep_speed: bool = False) -> Trajectory:
    """White position noise; the speed derived from the noisy positions, or kept (a filter's)."""
    rng = np.random.default_rng(seed)
    x = traj.x + sigma_m * rng.standard_normal(len(traj))
    y = traj.y + sigma_m * rng.standard_normal(len(traj))
    return from_positions(traj.t_s, x, y, speed=traj.speed if keep_speed else None)


def analytic_splits_x_m(length_m: float = 300.0) -> np.ndarray:
    """The sinusoid's apexes (x = λ/4 + kλ/2) and inflections (x = kλ/2), inside the path."""
    points = np.arange(WAVELENGTH_M / 4, length_m, WAVELENGTH_M / 4)
    return points[points < length_m - 1]


def inner_splits(segs: list[Segment], reasons=("extremum", "inflection")) -> list[Segment]:
    return [g for g in segs[1:] if g.start_reason in reasons]


def assert_tiles(traj: Trajectory, segs: list[Segment], cfg: SegmentationConfig = CFG) -> None:
    """The invariants: contiguous, covering, no longer than max_duration_s, curvature pieces long enough."""
    assert segs[0].start == 0 and segs[0].start_reason == "start"
    assert segs[-1].stop == len(traj) - 1 and segs[-1].end_reason == "end"
    for a, b in zip(segs[:-1], segs[1:]):
        assert a.stop == b.start and a.end_reason == b.start_reason
    assert all(g.stop > g.start for g in segs)
    steps = np.diff(traj.t_s)
    for g in segs:
        duration = traj.t_s[g.stop] - traj.t_s[g.start]
        assert duration <= cfg.max_duration_s + 1e-9 or (g.stop - g.start == 1 and steps[g.start] > cfg.max_duration_s)
    splits = [g.start for g in inner_splits(segs)]
    if splits:  # each curvature split at least min_length_m from the next and from the ends
        assert np.all(np.diff(arc_length_m(traj)[[0, *splits, len(traj) - 1]]) >= cfg.min_length_m - 1e-9)


@pytest.mark.parametrize("rate_hz", [10.0, 30.0])
def test_a_sinusoid_splits_at_its_apexes_and_inflections_within_a_metre(rate_hz):
    traj, x = sinusoid(rate_hz)
    segs = segment(traj)
    assert_tiles(traj, segs)
    splits = inner_splits(segs)
    assert len(splits) == len(segs) - 1  # 25 m pieces at 15 m/s: no duration cut
    np.testing.assert_allclose(x[[g.start for g in splits]], analytic_splits_x_m(), atol=1.0)
    reasons = [g.start_reason for g in splits]
    assert reasons == ["extremum", "inflection"] * 5 + ["extremum"]


@pytest.mark.parametrize("rate_hz", [20.0, 30.0])
@pytest.mark.parametrize("seed", range(5))
def test_five_cm_of_noise_moves_the_sinusoids_splits_by_under_two_metres_and_adds_none(rate_hz, seed):
    clean, x = sinusoid(rate_hz)
    traj = with_noise(clean, 0.05, seed)
    segs = segment(traj)
    assert_tiles(traj, segs)
    splits = inner_splits(segs)
    assert len(splits) == len(analytic_splits_x_m())
    np.testing.assert_allclose(x[[g.start for g in splits]], analytic_splits_x_m(), atol=2.0)


def test_curvature_is_signed_and_matches_an_arc_to_its_ends():
    left, right = synthetic.circle(50.0, 15.0, 10.0), synthetic.circle(-50.0, 15.0, 10.0)
    np.testing.assert_allclose(curvature_per_m(left, 7.5), 1 / 50.0, rtol=0.02)
    np.testing.assert_allclose(curvature_per_m(right, 7.5), -1 / 50.0, rtol=0.02)
    assert np.abs(curvature_per_m(synthetic.straight(15.0, 10.0), 7.5)).max() < 1e-9


@pytest.mark.parametrize("noise_m", [0.0, 0.05])
def test_a_circle_arc_is_cut_only_by_duration_into_equal_pieces(noise_m):
    traj = synthetic.circle(50.0, 15.0, 20.0)
    if noise_m:
        traj = with_noise(traj, noise_m, seed=1)
    segs = segment(traj)
    assert_tiles(traj, segs)
    assert [g.end_reason for g in segs] == ["max_duration"] * 3 + ["end"]
    durations = [traj.t_s[g.stop] - traj.t_s[g.start] for g in segs]
    np.testing.assert_allclose(durations, 5.0, atol=1 / 30)


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_a_straight_at_constant_speed_is_cut_only_by_duration(seed):
    traj = synthetic.straight(15.0, 30.0)
    if seed is not None:
        traj = with_noise(traj, 0.05, seed)
    segs = segment(traj)
    assert_tiles(traj, segs)
    assert len(segs) == 6
    assert all(g.end_reason in ("max_duration", "end") for g in segs)


def test_an_emergency_stop_on_a_straight_is_cut_by_duration_and_has_no_nan():
    traj = synthetic.coast_down(20.0, 12.0, 8.0)  # 8 m/s^2 from 20 m/s: stopped after 2.5 s
    segs = segment(traj)
    assert_tiles(traj, segs)
    assert [g.end_reason for g in segs] == ["max_duration", "max_duration", "end"]
    assert np.isfinite(curvature_per_m(traj, CFG.smoothing_scale_m)).all()


def iso_lane_change() -> tuple[Trajectory, np.ndarray]:
    """ISO 3888-1-like: 45 m straight, a 3.5 m offset over 30 m, 25 m in the offset lane, back over
    25 m, and 45 m straight, at 15 m/s; each transition's curvature a full sine (continuous)."""

    def ramp(x, x0, x1):
        u = np.clip((x - x0) / (x1 - x0), 0.0, 1.0)
        return u - np.sin(2 * np.pi * u) / (2 * np.pi)

    x = np.arange(0.0, 170.0, 0.5)
    return from_positions(x / 15.0, x, 3.5 * (ramp(x, 45.0, 75.0) - ramp(x, 100.0, 125.0))), x


def test_a_double_lane_change_splits_where_the_steering_reverses_and_in_the_offset_lane():
    traj, x = iso_lane_change()
    segs = segment(traj)
    assert_tiles(traj, segs)
    assert len(segs) == 4
    assert [g.start_reason for g in segs[1:]] == ["inflection", "extremum", "inflection"]
    first, middle, second = (x[g.start] for g in segs[1:])
    assert abs(first - 60.0) <= 1.0 and abs(second - 112.5) <= 1.0  # mid-way through each transition
    assert 80.0 <= middle <= 95.0  # the offset lane (75-100 m), where κ between two right-hand lobes peaks


def stop_on_a_sinusoid() -> tuple[Trajectory, np.ndarray, np.ndarray]:
    """10 m/s along the sinusoid, braking to stand 2 s at its x = 75 m apex, and on; and the
    samples of the standstill (speed below 0.5 m/s)."""
    t = np.arange(0.0, 36.0, 1 / 30)
    speed = 10.0 * (1 - synthetic.smooth_step(t, 5.5, 9.5) + synthetic.smooth_step(t, 11.5, 15.5))
    x = np.concatenate([[0.0], np.cumsum((speed[1:] + speed[:-1]) / 2 * np.diff(t))])
    traj = from_positions(t, x, AMPLITUDE_M * np.sin(2 * np.pi * x / WAVELENGTH_M))
    return traj, x, np.flatnonzero(traj.speed < CFG.standstill_speed_m_s)


@pytest.mark.parametrize("noise_m", [0.0, 0.05])
def test_a_stop_has_no_nan_and_no_curvature_split_inside_it(noise_m):
    traj, x, standing = stop_on_a_sinusoid()
    assert traj.t_s[standing[-1]] - traj.t_s[standing[0]] >= 2.0
    if noise_m:  # the positions jitter while the car stands; the speed is a filter's, as fused
        traj = with_noise(traj, noise_m, seed=3, keep_speed=True)
    assert np.isfinite(curvature_per_m(traj, CFG.smoothing_scale_m)).all()
    segs = segment(traj)
    assert_tiles(traj, segs)
    starts = [g.start for g in inner_splits(segs)]
    assert not any(standing[0] < i < standing[-1] for i in starts)
    # the apex the car stands on still splits, at the standstill's edge (within 0.5 m of driving)
    s = arc_length_m(traj)
    assert np.abs(s[starts] - s[standing[0]]).min() <= 0.5
    np.testing.assert_allclose(x[starts], analytic_splits_x_m(), atol=2.0 if noise_m else 1.0)


@pytest.mark.parametrize("min_length_m", [15.0, 30.0, 60.0])
def test_no_curvature_segment_is_shorter_than_the_minimum_length(min_length_m):
    traj, _ = sinusoid(length_m=400.0)
    ripple_m = 0.5 * np.sin(2 * np.pi * traj.x / 20.0)  # a turn point every 5 m
    wiggly = from_positions(traj.t_s, traj.x, traj.y + ripple_m)
    cfg = SegmentationConfig(min_length_m=min_length_m, max_duration_s=60.0)
    segs = segment(wiggly, cfg)
    assert_tiles(wiggly, segs, cfg)
    s = arc_length_m(wiggly)
    lengths = np.array([s[g.stop] - s[g.start] for g in segs])
    assert lengths.min() >= min_length_m
    assert len(segs) >= s[-1] / (2.5 * min_length_m)  # still split as often as the minimum allows


def test_a_sample_gap_longer_than_the_maximum_duration_is_its_own_segment():
    base = synthetic.straight(15.0, 20.0)
    t = np.where(base.t_s > 8.0, base.t_s + 7.0, base.t_s)  # a 7 s gap (a tunnel in a GPX track)
    traj = from_positions(t, base.x, base.y, speed=base.speed)
    segs = segment(traj)
    assert_tiles(traj, segs)
    assert any(g.stop - g.start == 1 and traj.t_s[g.stop] - traj.t_s[g.start] > 5.0 for g in segs)


def test_a_car_that_never_moves_is_cut_by_duration_only():
    t = np.arange(0.0, 12.0, 1 / 30)
    rng = np.random.default_rng(0)
    jitter_m = 0.05 * rng.standard_normal((2, len(t)))
    traj = from_positions(t, *jitter_m, speed=np.zeros_like(t))
    segs = segment(traj)
    assert_tiles(traj, segs)
    assert len(segs) == 3 and not inner_splits(segs)
    assert np.all(curvature_per_m(traj, 7.5) == 0.0)


@pytest.mark.parametrize(
    "field",
    ["min_length_m", "max_duration_s", "prominence_per_m", "dead_band_per_m", "smoothing_m", "relative_prominence"],
)
def test_a_setting_out_of_range_is_refused(field):
    with pytest.raises(ValueError, match=field):
        SegmentationConfig(**{field: 1.0 if field == "relative_prominence" else 0.0})


@pytest.mark.skipif(not CLIPS, reason="no sample clips with ground_truth.csv")
@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: p.name)
def test_a_sample_clips_true_ego_drive_gets_a_few_segments_per_ten_seconds(clip):
    from pipeline.evaluation.ground_truth import vehicle_truth

    traj = vehicle_truth(clip, until_first_contact=True)
    segs = segment(traj)
    assert_tiles(traj, segs)
    per_10_s = len(segs) / (traj.t_s[-1] - traj.t_s[0]) * 10.0
    assert 2.0 <= per_10_s <= 6.0
    bends = inner_splits(segs)
    if clip.name == "curvy_road":  # alternating 230-270 m bends
        assert len(bends) >= 4
    else:  # straight roads (rear_end's stop included): duration cuts only
        assert bends == []
