"""SfM: camera poses of keyframes by COLMAP structure from motion (see stage.py).

``keyframes`` groups the KLT observations by frame and picks keyframes by parallax; ``database``
writes them into a COLMAP database (keypoints, matches along the tracks, two-view geometry), and
``sift`` is COLMAP's own matching as a baseline; ``mapping`` runs the mappers from candidate
initial pairs and keeps the best-supported model; ``logs`` routes COLMAP's log into the stage
folder; ``config`` holds the stage's settings and ``stage`` runs the steps in order.
"""
from stages.sfm.config import SfmConfig
from stages.sfm.mapping import early_init_pairs, model_support
from stages.sfm.stage import SfmResult, run

__all__ = ["SfmConfig", "SfmResult", "early_init_pairs", "model_support", "run"]
