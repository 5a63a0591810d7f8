"""SfM: camera poses of keyframes by COLMAP structure from motion (see stage.py)."""
from stages.sfm.stage import SfmConfig, SfmResult, early_init_pairs, model_support, run

__all__ = ["SfmConfig", "SfmResult", "early_init_pairs", "model_support", "run"]
