"""The sfm stage's settings (beside the stage, read by each of its steps)."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, PositiveFloat, PositiveInt

from stages.config import Fraction, OpenAngle, stage_config


@stage_config
class SfmConfig:
    mapper: Literal["incremental", "global"] = "incremental"
    matcher: Literal["klt", "sift"] = "klt"
    keyframe_parallax_px: PositiveFloat = 8.0
    """A new keyframe when the tracks' median displacement since the last keyframe reaches this.
    In open country the median is set by far points while near ones die within a few frames;
    at 12 px the curvy_road model broke (8.5% of path) unless the initial pair was lucky, at
    8 px every initial pair tried gave 0.30-0.34% (intersection and rear_end 0.2% at both)."""
    keyframe_min_overlap: Fraction = 0.5
    """... or when fewer than this fraction of the tracks joining the last two keyframes remain."""
    match_window: PositiveInt = 6
    """Keyframes matched with each of the next ``match_window`` keyframes sharing its tracks."""
    min_pair_matches: Annotated[int, Field(ge=5)] = 30
    """Fewest shared tracks of a keyframe pair written as matches (a relative pose needs five)."""
    init_max_forward_motion: Fraction = 1.0
    """COLMAP's limit on how much of an initial pair's baseline lies along the view; a dashcam
    moves along its optical axis, and COLMAP's default (0.95) rejects every such pair."""
    init_min_tri_angle_deg: OpenAngle = 8.0
    """Smallest median triangulation angle of the initial pair (COLMAP's default is 16)."""
    max_reprojection_error_px: PositiveFloat = 1.0
    """Largest reprojection error of a kept point; matched to KLT's sub-pixel tracks (COLMAP's
    4 px suits SIFT, and lets wrong points through on a low-texture country road)."""
    registration_max_error_px: PositiveFloat = 4.0
    """Largest reprojection error of an inlier when registering a keyframe (its first pose
    estimate, before bundle adjustment). At 1 px curvy_road split into five models (the
    points a new keyframe sees have drifted by 1-4 px until bundle adjustment); at 2 px into
    overlapping wrong ones; at 4 px, with points still filtered at 1 px, one model."""
    min_tri_angle_deg: OpenAngle = 0.5
    """Smallest triangulation angle of a created or kept point (COLMAP's 1.5 discards the far
    points that carry the scale along a straight road: curvy_road 0.30% of path at 0.5,
    0.54% at 1.5)."""
    init_pair_candidates: PositiveInt = 2
    """Initial pairs tried: the early wide pairs of the drive (``early_init_pairs``), or COLMAP's
    own search where the drive has none;
    the model explaining the most observations wins (``model_support``). Each costs a full
    mapping; the extra ones run alongside in worker processes (intersection's sfm stage: 55 s
    for two one after the other, 28 s side by side on two cores). With 12 px keyframes COLMAP's pick
    broke curvy_road (8.5% of path) and the early pair gave 0.31%; with 10 px the widest early
    pair, (1, 7), broke too (4.2%) and only a third, (2, 8), was sound (0.41%; 86 s at 3)."""
    global_ba_growth: Annotated[float, Field(gt=1)] = 1.4
    """Global bundle adjustment each time the model has grown by this factor in keyframes or
    points (COLMAP: 1.1); local bundle adjustment after every keyframe in between. With 3
    refinement passes, on the three clips (two initial pairs side by side): 0.19-0.27 s per
    keyframe against 0.40-0.54 s at COLMAP's 1.1 and 5 passes (and its own pair search); SfM
    0.31 / 0.20 / 0.18% of path (curvy_road, intersection, rear_end) against 0.36 / 0.16 / 0.20%;
    the fused RPE(1 s) 0.108 / 0.083 / 0.020 m against 0.107 / 0.081 / 0.020 m. At 2.0 and 5
    passes SfM was as good (0.38 / 0.14 / 0.17%) but curvy_road's fused RPE 22% worse (0.131 m):
    fewer global adjustments leave more local error in the relative motion that fuse uses."""
    global_ba_refinements: PositiveInt = 3
    """Passes of each global bundle adjustment (filter, retriangulate, adjust again; COLMAP: 5).
    curvy_road at growth 1.4: 0.31% of path at 3 passes, 0.41% at 5, 0.46-0.64% at 2, 0.62% at 1."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    """COLMAP's random seed, for reproducible models (a non-negative C int)."""
    threads: PositiveInt = 1
    """COLMAP's threads. One makes a model reproducible: multithreaded bundle adjustment gave a
    different model on every run with the same seed (curvy_road: 4.8% then 0.63% of path)."""
