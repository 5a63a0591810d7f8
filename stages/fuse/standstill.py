"""Standstill from the data itself: GPS Doppler speed and (when the track stage measured it) the
median KLT flow must both be near zero. Zero-motion factors go only into these spans.

Thresholds come from the inputs: the GPS speed noise is measured from the log (MAD of second
differences, which cancel smooth acceleration), and the flow threshold is that speed converted
to pixels by the flow-per-speed ratio measured while driving.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter

from stages import robust
from stages.fuse.inputs import Gps
from stages.spans import true_runs

SPEED_NOISE_K = 3.0
"""A fix is still when its speed is within this many noise sigmas of zero."""
DRIVING_M_S = 2.0
"""Frames above this GPS speed calibrate the flow-per-speed ratio."""


def samples_in(window_s: float, t_s: np.ndarray) -> int:
    """How many samples of the (roughly regular) series ``t_s`` span ``window_s`` (at least one)."""
    return max(1, int(round(window_s / float(np.median(np.diff(t_s)))))) if len(t_s) > 1 else 1


def still_frames(frame_t_s: np.ndarray, gps: Gps, flow: dict | None, floor_m_s: float, min_span_s: float, margin_s: float):
    """Per-frame standstill mask, its spans, and the thresholds used.

    A frame is still when it lies between two consecutive still fixes (speed below threshold),
    so a span ends at the last still fix before the car moves; each span is then shrunk by
    ``margin_s`` at both ends, where a creeping car's Doppler speed is within the noise.
    With flow, its frames must also be below the flow threshold. Both tests are median-filtered
    over ``margin_s`` first, so a fix or a frame of noise does not split a stop (a 10 Hz log
    with |N(0, 0.05)| m/s of Doppler noise at rest crosses a 0.1 m/s threshold every few seconds).
    """
    speed = gps.speed_m_s
    if not np.isfinite(speed).sum() >= 5:
        return np.zeros(len(frame_t_s), bool), [], {"speed_m_s": None, "flow_px": None}
    threshold = max(floor_m_s, SPEED_NOISE_K * robust.white_noise_sigma(speed))
    still_fix = np.isfinite(speed) & (speed < threshold)
    # motion must show for longer than the margin: one noisy fix in a stop is not the car moving
    still_fix = median_filter(still_fix, size=samples_in(margin_s, gps.t_s) | 1, mode="nearest")
    k = np.clip(np.searchsorted(gps.t_s, frame_t_s, side="right") - 1, 0, len(gps) - 2)
    inside = (frame_t_s >= gps.t_s[0]) & (frame_t_s <= gps.t_s[-1])
    still = inside & still_fix[k] & still_fix[k + 1]
    flow_px = None
    if flow is not None:
        flow_px, flow_still = flow_threshold(frame_t_s, gps, flow, threshold, margin_s)
        still &= flow_still
    runs = [(float(frame_t_s[a]), float(frame_t_s[b - 1])) for a, b in true_runs(still)]  # first and last still frame
    spans = [(a + margin_s, b - margin_s) for a, b in runs if b - a - 2 * margin_s >= min_span_s]
    keep = np.zeros_like(still)
    for a, b in spans:
        keep |= (frame_t_s >= a) & (frame_t_s <= b)
    return keep, spans, {"speed_m_s": threshold, "flow_px": flow_px}


def flow_threshold(frame_t_s: np.ndarray, gps: Gps, flow: dict, speed_threshold_m_s: float, window_s: float):
    """Flow threshold (px) = speed threshold x median(flow / speed) while driving; per-frame test
    of the flow median-filtered over ``window_s``.

    Frames without a flow value (the first frame has no predecessor) are interpolated over, so
    one NaN does not poison the median and with it every standstill. The filter keeps one
    frame's flicker from splitting a standstill (rear_end: a single frame at 0.07 px against a
    0.057 px threshold cut 0.67 s of zero-motion factors out of its stop); a car that moves
    shows for longer than the window, which the span margins of the same length absorb."""
    measured = np.isfinite(flow["median_flow_px"])
    flow_px = np.interp(frame_t_s, flow["t_s"][measured], flow["median_flow_px"][measured])
    flow_px = median_filter(flow_px, size=samples_in(window_s, frame_t_s) | 1, mode="nearest")
    speed = np.interp(frame_t_s, gps.t_s, np.nan_to_num(gps.speed_m_s))
    driving = speed > DRIVING_M_S
    if driving.sum() < 10:
        return None, np.ones(len(frame_t_s), bool)
    threshold_px = float(speed_threshold_m_s * np.median(flow_px[driving] / speed[driving]))
    return threshold_px, flow_px < threshold_px
