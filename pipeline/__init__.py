"""Orchestration of reenact: the CLI, the scene schema, the run manifest and the stage registry."""
from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("reenact")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"
