"""KLT observations grouped by frame, and the keyframes chosen among them by parallax."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stages.sfm.config import SfmConfig


@dataclass(frozen=True)
class TrackTable:
    """KLT observations grouped by frame."""

    track_id: np.ndarray
    frame: np.ndarray
    xy: np.ndarray
    starts: np.ndarray
    """Index of each frame's first observation (observations sorted by frame, then track)."""

    @classmethod
    def from_npz(cls, data: dict[str, np.ndarray], frames: int) -> "TrackTable":
        order = np.lexsort((data["track_id"], data["frame"]))
        frame = data["frame"][order]
        xy = np.column_stack([data["x"], data["y"]])[order].astype(np.float64)
        return cls(data["track_id"][order], frame, xy, np.searchsorted(frame, np.arange(frames + 1)))

    def at(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        s, e = self.starts[frame], self.starts[frame + 1]
        return self.track_id[s:e], self.xy[s:e]


def select_keyframes(tracks: TrackTable, frames: int, cfg: SfmConfig) -> list[int]:
    """Frames where the tracks have moved ``keyframe_parallax_px`` since the last keyframe, or
    where the tracks linking the last two keyframes are dying out (and the view has moved).

    Monocular scale passes from one keyframe pair to the next only through points seen in both,
    so a keyframe is placed before too few of the tracks that join the previous keyframe to the
    last survive. Counting only those tracks, not all of the last keyframe's, ignores corners
    that die within a frame or two of being seeded (near road at speed), which link nothing.
    """
    keyframes = [0]
    last_ids, last_xy = tracks.at(0)
    linking = last_ids
    for k in range(1, frames):
        ids, xy = tracks.at(k)
        common, i_last, i_now = np.intersect1d(last_ids, ids, assume_unique=True, return_indices=True)
        parallax = float(np.median(np.linalg.norm(xy[i_now] - last_xy[i_last], axis=1))) if len(common) else np.inf
        surviving = np.count_nonzero(np.isin(linking, common, assume_unique=True)) / max(len(linking), 1)
        links_dying = surviving < cfg.keyframe_min_overlap and parallax >= cfg.keyframe_parallax_px / 3
        if parallax >= cfg.keyframe_parallax_px or links_dying:
            keyframes.append(k)
            linking = common
            last_ids, last_xy = ids, xy
    return keyframes
