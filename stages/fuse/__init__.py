"""Fuse: SfM + GPS -> metric trajectory of the vehicle reference point (see stage.py)."""
from stages.fuse.stage import FuseConfig, FuseResult, run

__all__ = ["FuseConfig", "FuseResult", "run"]
