"""Standstill spans from GPS speed and KLT flow (stages/fuse/standstill.py)."""
import numpy as np

from stages.fuse import standstill
from stages.fuse.inputs import Gps

FPS, GPS_HZ = 30.0, 10.0


def stop_and_go(flow_flicker_at_s: float | None = None):
    """A car at 10 m/s that stops from 4 to 8 s; flow 2 px per m/s of speed, plus GPS speed noise."""
    rng = np.random.default_rng(0)
    frames = np.arange(0, 12, 1 / FPS)
    fixes = np.arange(0, 12, 1 / GPS_HZ)
    speed = lambda t: np.where((t >= 4) & (t <= 8), 0.0, 10.0)  # noqa: E731
    gps_speed = np.abs(speed(fixes) + rng.normal(0, 0.05, len(fixes)))
    gps = Gps(fixes, np.zeros((len(fixes), 3)), np.ones(len(fixes)), gps_speed, np.zeros(len(fixes)))
    flow = 2.0 * speed(frames) + np.abs(rng.normal(0, 0.005, len(frames)))
    if flow_flicker_at_s is not None:
        flow[np.argmin(np.abs(frames - flow_flicker_at_s))] = 0.5  # one frame of flicker: not motion
    return frames, gps, {"t_s": frames, "median_flow_px": flow}


def spans(frames, gps, flow):
    _, found, _ = standstill.still_frames(frames, gps, flow, floor_m_s=0.1, min_span_s=0.5, margin_s=0.3)
    return found


def test_a_stop_is_one_span_inside_the_true_stop():
    found = spans(*stop_and_go())
    assert len(found) == 1
    a, b = found[0]
    assert 4.0 <= a < 4.6 and 7.4 < b <= 8.0


def test_one_frame_of_flow_flicker_does_not_split_a_stop():
    assert spans(*stop_and_go(flow_flicker_at_s=6.0)) == spans(*stop_and_go())
