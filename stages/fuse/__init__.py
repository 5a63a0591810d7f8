"""Fuse: SfM + GPS -> metric trajectory of the vehicle reference point (see stage.py)."""
from stages.fuse.config import FuseConfig, FuseResult
from stages.fuse.stage import run

__all__ = ["FuseConfig", "FuseResult", "run"]
