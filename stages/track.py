"""Track: Shi-Tomasi corners followed by pyramidal Lucas-Kanade (KLT, paper sec. 6.2).

Each frame pair is tracked forward and then backward; a track survives only if the backward
track returns to where it started (forward-backward consistency). Corners are re-seeded on a
grid so the count stays up and spread over the image. The hood/dashboard is masked, from the
camera file or found as the bottom band whose features do not move while the car does.

OpenCV's Python binding cannot take the pyramids of ``buildOpticalFlowPyramid`` as input
(opencv/opencv#4777), so each call builds its own (0.35 ms at 640x360, against several ms of
LK iterations).
Writes ``track/tracks.npz`` (track_id, frame, x, y) and ``track/flow.csv``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
from pydantic import Field, NonNegativeInt, PositiveFloat, PositiveInt
from scipy.spatial import cKDTree

from stages.artifacts import Run, read_camera, read_frame_times
from stages.config import Fraction, stage_config
from stages.errors import InputError
from stages.video import iter_frames, prefetched

STAGE = "track"


@stage_config
class TrackConfig:
    max_features: PositiveInt = 1000
    """Corners tracked per frame; re-seeding tops the count up to this."""
    grid_cols: PositiveInt = 8
    grid_rows: PositiveInt = 6
    """Re-seeding grid: each cell gets an equal share of ``max_features``, scaled by its tracks' survival."""
    survival_memory_frames: Annotated[float, Field(ge=1)] = 10.0
    """Time constant of each grid cell's running track-survival rate (see ``KltTracker._reseed``);
    at least a frame, as each frame blends in its inverse."""
    reseed_below: Fraction = 0.9
    """Re-seed when fewer than this fraction of ``max_features`` survive."""
    min_distance_px: PositiveFloat = 5.0
    """Closest distance between two corners (8 px left the budget unfilled on low-texture rural scenes)."""
    quality_level: Annotated[float, Field(gt=0, le=1)] = 0.001
    """Shi-Tomasi corner quality relative to the best corner of the frame; low, because one
    high-contrast lane marking otherwise vetoes the weak asphalt, foliage and hill texture."""
    window_px: Annotated[int, Field(ge=3)] = 11
    """LK window; a small one follows the deforming patches of near road better than 21 px
    (OpenCV needs at least 3 px; it need not be odd)."""
    pyramid_levels: NonNegativeInt = 3
    fb_threshold_px: PositiveFloat = 1.0
    """Largest forward-backward error of a kept track."""
    min_features: NonNegativeInt = 50
    """Fewer trackable corners per frame on average than this is an error (dark/textureless)."""
    hood_still_px: PositiveFloat = 0.25
    """A feature moving less than this while the scene moves by ``hood_scene_px`` is on the hood."""
    hood_scene_px: PositiveFloat = 2.0


@dataclass
class TrackResult:
    frames: int
    features_mean: float
    features_min: int
    mean_track_length_frames: float
    tracks: int
    fb_rejected_fraction: float
    """Fraction of forward-tracked features dropped by the forward-backward check."""
    klt_frames_per_s: float
    """The tracking loop alone (LK both ways, checks, re-seeding), without the decoding and the
    corner detection that run ahead of it in a thread."""
    stage_frames_per_s: float
    hood_mask_rows: int
    """Rows masked at the bottom: from the camera file or detected, whichever is larger."""
    hood_rows_detected: int


class KltTracker:
    """Frame-by-frame KLT with forward-backward check and grid re-seeding."""

    def __init__(self, cfg: TrackConfig, width: int, height: int, hood_rows: int):
        self.cfg = cfg
        self.width, self.height = width, height
        self.lk = dict(winSize=(cfg.window_px, cfg.window_px), maxLevel=cfg.pyramid_levels,
                       criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 0.03))  # fmt: skip
        self.detect_mask = np.full((height, width), 255, np.uint8)
        self.detect_mask[height - hood_rows :] = 0
        self.cell_w, self.cell_h = width / cfg.grid_cols, height / cfg.grid_rows
        self.cells = cfg.grid_cols * cfg.grid_rows
        self.survival = np.ones(self.cells)  # running per-frame survival rate of each cell's tracks
        self.points = np.zeros((0, 2), np.float32)
        self.ids = np.zeros(0, np.int64)
        self.next_id = 0
        self.previous: np.ndarray | None = None
        self.tracked = 0
        self.rejected_fb = 0

    def detect(self, gray: np.ndarray) -> np.ndarray:
        """Shi-Tomasi corners of a frame outside the hood, strongest first: a function of the frame
        alone, so that it can run ahead of the tracking (``video.prefetched``)."""
        found = cv2.goodFeaturesToTrack(
            gray, self.cfg.max_features * 2, self.cfg.quality_level, self.cfg.min_distance_px, mask=self.detect_mask
        )
        return np.zeros((0, 2), np.float32) if found is None else found.reshape(-1, 2)

    def step(self, gray: np.ndarray, corners: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
        """Advance to ``gray`` (``corners``: its ``detect``, if made already): (track ids,
        positions, median flow of the surviving tracks)."""
        flow_px = np.nan
        if self.previous is not None and len(self.points):
            flow_px = self._track(self.previous, gray)
        if len(self.points) < self.cfg.reseed_below * self.cfg.max_features:
            self._reseed(self.detect(gray) if corners is None else corners)
        self.previous = gray
        return self.ids, self.points, flow_px

    def _track(self, previous: np.ndarray, gray: np.ndarray) -> float:
        start = self.points.reshape(-1, 1, 2)
        forward, ok_f, _ = cv2.calcOpticalFlowPyrLK(previous, gray, start, None, **self.lk)
        back, ok_b, _ = cv2.calcOpticalFlowPyrLK(gray, previous, forward, None, **self.lk)
        forward, back = forward.reshape(-1, 2), back.reshape(-1, 2)
        ok_f = ok_f.ravel().astype(bool)
        consistent = ok_b.ravel().astype(bool) & (np.linalg.norm(back - self.points, axis=1) < self.cfg.fb_threshold_px)
        inside = (
            (forward[:, 0] >= 0) & (forward[:, 0] < self.width) & (forward[:, 1] >= 0)
            & (forward[:, 1] < self.height) & (self.detect_mask[
                np.clip(forward[:, 1], 0, self.height - 1).astype(int), np.clip(forward[:, 0], 0, self.width - 1).astype(int)
            ] > 0)
        )  # fmt: skip
        self.tracked += int(ok_f.sum())
        self.rejected_fb += int((ok_f & ~consistent).sum())
        keep = ok_f & consistent & inside
        self._update_survival(keep)
        flow = np.linalg.norm(forward[keep] - self.points[keep], axis=1)
        self.points, self.ids = forward[keep].astype(np.float32), self.ids[keep]
        return float(np.median(flow)) if len(flow) else np.nan

    def _cell(self, points: np.ndarray) -> np.ndarray:
        col = np.minimum((points[:, 0] / self.cell_w).astype(int), self.cfg.grid_cols - 1)
        row = np.minimum((points[:, 1] / self.cell_h).astype(int), self.cfg.grid_rows - 1)
        return row * self.cfg.grid_cols + col

    def _update_survival(self, kept: np.ndarray) -> None:
        """Blend this step's survival rate of each cell's tracks into its running rate."""
        cell = self._cell(self.points)
        started = np.bincount(cell, minlength=self.cells)
        survived = np.bincount(cell, weights=kept, minlength=self.cells)
        seen = started > 0
        blend = 1.0 / self.cfg.survival_memory_frames
        self.survival[seen] += blend * (survived[seen] / started[seen] - self.survival[seen])

    def _reseed(self, candidates: np.ndarray) -> None:
        """Add the best new corners away from existing tracks: first each grid cell up to its
        share, then, for cells with too little texture to fill theirs, the rest (corners in the
        cells with the best survival first).

        A cell's share is scaled by its tracks' survival rate: where tracks die within a frame or
        two (near road at speed, whose patches deform faster than LK can follow) new corners
        would only be counted once and lost, so the budget goes where tracks live long."""
        if not len(candidates):
            return
        if len(self.points):
            distance, _ = cKDTree(self.points).query(candidates, distance_upper_bound=self.cfg.min_distance_px)
            candidates = candidates[~np.isfinite(distance)]
        share = self.cfg.max_features / self.cells * self.survival
        room = share.astype(int) - np.bincount(self._cell(self.points), minlength=self.cells)
        cell = self._cell(candidates)
        order = np.argsort(cell, kind="stable")
        rank = np.empty(len(cell), int)
        rank[order] = np.arange(len(cell)) - np.searchsorted(cell[order], cell[order])
        in_share = rank < room[cell]
        spare = max(self.cfg.max_features - len(self.points) - int(in_share.sum()), 0)
        rest = candidates[~in_share][np.argsort(-self.survival[cell[~in_share]], kind="stable")]
        new = np.vstack([candidates[in_share], rest[:spare]])
        self.points = np.vstack([self.points, new]).astype(np.float32)
        self.ids = np.concatenate([self.ids, np.arange(self.next_id, self.next_id + len(new))])
        self.next_id += len(new)


def detect_hood_rows(
    frame: np.ndarray, track_id: np.ndarray, y: np.ndarray, step_px: np.ndarray, scene_flow_px: np.ndarray,
    cfg: TrackConfig, height: int,
) -> int:  # fmt: skip
    """Rows at the bottom where most features stand still while the scene moves (the hood)."""
    moving = scene_flow_px[frame] > cfg.hood_scene_px
    if moving.sum() < 100:
        return 0
    still = step_px[moving] < cfg.hood_still_px
    band_px = 8
    bands = height // band_px
    band_from_bottom = np.minimum(((height - 1 - y[moving]) / band_px).astype(int), bands - 1)
    total = np.bincount(band_from_bottom, minlength=bands)
    still_count = np.bincount(band_from_bottom, weights=still, minlength=bands)
    still_band = (total >= 5) & (still_count >= 0.5 * total)
    hood_bands = int(np.argmin(still_band)) if not still_band.all() else bands  # contiguous from the bottom
    if hood_bands == 0:
        return 0
    # The edge can lie anywhere in the first band that moves (its features straddle it), and
    # corners within half a window of the edge see hood pixels in their window too.
    return (hood_bands + 1) * band_px + cfg.window_px // 2


def observation_steps(track_id: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Each observation's displacement from the same track's previous observation (NaN if first)."""
    order = np.lexsort((np.arange(len(track_id)), track_id))
    step = np.full(len(track_id), np.nan)
    same = track_id[order][1:] == track_id[order][:-1]
    d = np.hypot(np.diff(x[order]), np.diff(y[order]))
    step[order[1:][same]] = d[same]
    return step


def run(run: Run, cfg: TrackConfig) -> TrackResult:
    scene = run.scene()
    camera = read_camera(run)
    frames_t = read_frame_times(run)
    if scene.video is None:
        raise InputError(run.root / Run.SCENE, "the scene has no video to track")
    tracker = KltTracker(cfg, camera.width, camera.height, camera.hood_mask_rows)
    ids, frames, xs, ys, flow, counts = [], [], [], [], [], []
    start = time.perf_counter()
    klt_s = 0.0
    # Decoding and corner detection run a few frames ahead on the second core (the same corners
    # as detecting in the loop; curvy_road, which re-seeds every frame: 81 -> 130 frames/s).
    with prefetched(iter_frames(scene.video, gray=True), tracker.detect) as decoded:
        for k, (gray, corners) in enumerate(run.progress(decoded, len(frames_t), "track")):
            t0 = time.perf_counter()
            track_ids, points, flow_px = tracker.step(gray, corners)
            klt_s += time.perf_counter() - t0
            ids.append(track_ids.copy())
            frames.append(np.full(len(track_ids), k, np.int32))
            xs.append(points[:, 0].copy())
            ys.append(points[:, 1].copy())
            flow.append(flow_px)
            counts.append(len(track_ids))
    stage_s = time.perf_counter() - start
    n = len(counts)
    counts = np.asarray(counts)
    if counts.mean() < cfg.min_features:
        raise InputError(
            scene.video,
            f"only {counts.mean():.0f} trackable features per frame on average over {n} frames "
            f"(need {cfg.min_features}); too dark or textureless to track",
        )
    track_id, frame = np.concatenate(ids), np.concatenate(frames)
    x, y = np.concatenate(xs), np.concatenate(ys)
    scene_flow = np.nan_to_num(np.asarray(flow))
    hood_detected = detect_hood_rows(frame, track_id, y, observation_steps(track_id, x, y), scene_flow, cfg, camera.height)
    hood_rows = max(camera.hood_mask_rows, hood_detected)
    keep = y < camera.height - hood_rows
    track_id, frame, x, y = track_id[keep], frame[keep], x[keep], y[keep]
    lengths = np.bincount(np.unique(track_id, return_inverse=True)[1])
    run.write_npz(STAGE, "tracks.npz", track_id=track_id.astype(np.int64), frame=frame, x=x, y=y)
    per_frame = np.bincount(frame, minlength=n)
    run.write_table(
        STAGE, "flow.csv", {"frame": np.arange(n), "t_s": frames_t[:n], "features": per_frame, "median_flow_px": np.asarray(flow)}
    )
    return TrackResult(
        frames=n,
        features_mean=float(per_frame.mean()),
        features_min=int(per_frame.min()),
        mean_track_length_frames=float(lengths.mean()),
        tracks=len(lengths),
        fb_rejected_fraction=tracker.rejected_fb / max(tracker.tracked, 1),
        klt_frames_per_s=n / klt_s,
        stage_frames_per_s=n / stage_s,
        hood_mask_rows=hood_rows,
        hood_rows_detected=hood_detected,
    )
