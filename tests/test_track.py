"""The KLT tracker on images with known motion, the hood detector, and textureless input."""
from __future__ import annotations

import threading

import cv2
import numpy as np
import pytest

from stages import track
from stages.errors import InputError
from stages.track import KltTracker, TrackConfig, detect_hood_rows, observation_steps
from stages.video import prefetched

W, H = 320, 180


def texture(seed=0, size=(H * 2, W * 2)):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur((rng.random(size) * 255).astype(np.float32), (0, 0), 2.0)


def shifted(image, dx, dy):
    m = np.float32([[1, 0, -dx], [0, 1, -dy]])
    return np.clip(cv2.warpAffine(image, m, (W, H), flags=cv2.INTER_CUBIC), 0, 255).astype(np.uint8)


def test_tracks_follow_a_known_sub_pixel_shift():
    base, tracker = texture(), KltTracker(TrackConfig(max_features=400), W, H, 0)
    ids0, p0, _ = tracker.step(shifted(base, 0, 0))
    ids0, p0 = ids0.copy(), p0.copy()
    ids1, p1, flow_px = tracker.step(shifted(base, 2.5, 1.25))
    common, i0, i1 = np.intersect1d(ids0, ids1, return_indices=True)
    assert len(common) > 0.8 * len(ids0)
    error = (p1[i1] - p0[i0]) - [-2.5, -1.25]
    assert np.median(np.linalg.norm(error, axis=1)) < 0.05
    assert flow_px == pytest.approx(np.hypot(2.5, 1.25), abs=0.05)


def test_reseeding_keeps_the_feature_count_up_as_the_view_moves():
    base, cfg = texture(), TrackConfig(max_features=400)
    tracker = KltTracker(cfg, W, H, 0)
    counts = [len(tracker.step(shifted(base, 4.0 * k, 0))[0]) for k in range(40)]
    assert min(counts[1:]) >= cfg.reseed_below * cfg.max_features * 0.9


def test_forward_backward_check_drops_tracks_on_a_changed_patch():
    base = texture()
    tracker = KltTracker(TrackConfig(max_features=400), W, H, 0)
    first_ids = tracker.step(shifted(base, 0, 0))[0].copy()
    second = shifted(base, 1.0, 0)
    second[:, : W // 2] = shifted(texture(seed=7), 0, 0)[:, : W // 2]  # left half replaced
    ids, points, _ = tracker.step(second)
    survived = np.isin(ids, first_ids)
    assert tracker.rejected_fb > 0
    left, right = points[:, 0] < W // 2 - 15, points[:, 0] > W // 2 + 15
    assert np.sum(survived & left) < 0.1 * np.sum(survived & right)


def test_the_hood_is_found_as_the_bottom_band_that_never_moves():
    base, hood = texture(), texture(seed=3)[:40, :W].astype(np.uint8)
    cfg = TrackConfig(max_features=400)
    tracker = KltTracker(cfg, W, H, 0)
    ids, frames, ys, xs, flows = [], [], [], [], []
    for k in range(30):
        image = shifted(base, 3.0 * k, 2.0 * k)
        image[H - 40 :] = hood
        track_ids, points, flow_px = tracker.step(image)
        ids.append(track_ids.copy()), frames.append(np.full(len(track_ids), k))
        xs.append(points[:, 0].copy()), ys.append(points[:, 1].copy()), flows.append(flow_px)
    track_id, frame, x, y = map(np.concatenate, (ids, frames, xs, ys))
    rows = detect_hood_rows(frame, track_id, y, observation_steps(track_id, x, y), np.nan_to_num(flows), cfg, H)
    # All of the hood, and at most one 8-px band and half a KLT window more.
    assert 40 <= rows <= 40 + 8 + cfg.window_px // 2


def test_a_textureless_clip_is_an_error_after_counting(make_clip, tmp_path):
    from pipeline.runner import prepare_run, run_stage
    from pipeline.registry import BY_NAME

    clip = make_clip()
    writer = cv2.VideoWriter(str(clip / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30, (160, 96))
    for _ in range(30):
        writer.write(np.full((96, 160, 3), 12, np.uint8))
    writer.release()
    run = prepare_run(clip, tmp_path / "run", quiet=True)
    run_stage(run, BY_NAME["ingest"], BY_NAME["ingest"].config(), False, print)
    with pytest.raises(InputError, match=r"only 0 trackable features per frame .* too dark or textureless"):
        run_stage(run, BY_NAME["track"], track.TrackConfig(), False, print)
    assert not (tmp_path / "run" / "track").exists()


def test_corners_detected_ahead_give_the_tracks_of_the_plain_loop():
    base = texture(seed=3)
    images = [shifted(base, 3.0 * k, 0.5 * k) for k in range(25)]
    plain, ahead = (KltTracker(TrackConfig(max_features=400), W, H, 0) for _ in range(2))
    with prefetched(images, ahead.detect) as decoded:
        for image, (same, corners) in zip(images, decoded):
            ids_a, points_a, flow_a = (np.copy(v) for v in plain.step(image))
            ids_b, points_b, flow_b = ahead.step(same, corners)
            assert np.array_equal(ids_a, ids_b) and np.array_equal(points_a, points_b)
            assert np.array_equal([flow_a], [flow_b], equal_nan=True)


def test_prefetching_keeps_the_order_and_raises_the_threads_error_in_the_loop():
    with prefetched(range(50), lambda k: k * k, depth=3) as pairs:
        assert list(pairs) == [(k, k * k) for k in range(50)]

    def broken(k):
        if k == 7:
            raise InputError("video.mp4", "frame 7 is damaged")
        return k

    seen = []
    with pytest.raises(InputError, match="frame 7"), prefetched(range(50), broken) as pairs:
        seen.extend(k for k, _ in pairs)
    assert seen == list(range(7))


def test_leaving_the_loop_early_stops_the_thread():
    produced = []
    with prefetched(range(10_000), produced.append, depth=2) as pairs:
        next(pairs)
    assert len(produced) <= 5  # the thread stopped within its queue's depth, not at the end
    assert not any(t.name == "prefetch" for t in threading.enumerate())
