"""The run manifest ``run.json``: inputs with sha256, resolved config, per-stage status, versions."""
from __future__ import annotations

import datetime as dt
import functools
import hashlib
import json
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Callable

from pipeline import __version__
from stages.artifacts import Run, read_json, to_jsonable, write_json

PACKAGES = (
    "numpy", "scipy", "opencv-python-headless", "pycolmap", "gtsam", "mujoco", "rerun-sdk",
    "pymap3d", "pynmea2", "gpxpy", "pydantic", "typer", "tqdm", "PyYAML", "filelock",
)  # fmt: skip


def now_utc() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


_HASHED: dict[tuple[str, int, int, int], str] = {}
"""sha256 by (path, inode, size, mtime in ns): a command checks the same outputs several times."""


def sha256_file(path: Path) -> str:
    stat = Path(path).stat()
    key = (str(Path(path).resolve()), stat.st_ino, stat.st_size, stat.st_mtime_ns)
    if key not in _HASHED:
        digest = hashlib.sha256()
        with Path(path).open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        _HASHED[key] = digest.hexdigest()
    return _HASHED[key]


def fingerprint(*parts: Any) -> str:
    """A stable hash of JSON-able parts (configs, input hashes, upstream fingerprints)."""
    text = json.dumps(to_jsonable(parts), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def package_versions() -> dict[str, str]:
    return dict(_package_versions())


@functools.cache  # installed versions do not change under a running process; reading them costs ~30 ms
def _package_versions() -> tuple[tuple[str, str], ...]:
    found = {"python": platform.python_version(), "reenact": __version__}
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return tuple(found.items())


class Manifest:
    """``run.json`` read on open, updated in memory, written atomically on every change.

    A damaged ``run.json`` (edited by hand, or cut short by a full disk) is moved aside and a new
    one begun: nothing in it is needed to serve a result, since every stage output describes
    itself (``<stage>/provenance.json``), so a damaged manifest costs at most a re-run.
    """

    def __init__(self, run: Run, report: Callable[[str], None] = lambda line: None):
        self.path = run.root / Run.MANIFEST
        self.data: dict[str, Any] = self._load(report)
        self.data.setdefault("stages", {})
        for name, record in self.data["stages"].items():
            if record.get("status") == "running":  # its process died: the caller holds the lock now
                record.update(status="failed", error="interrupted: the process ended before the stage finished")

    def _load(self, report: Callable[[str], None]) -> dict[str, Any]:
        if not self.path.exists():
            return {"created_utc": now_utc()}
        try:
            data = read_json(self.path)
            stages, config = data.get("stages", {}), data.get("config", {})
            if isinstance(stages, dict) and all(isinstance(r, dict) for r in stages.values()) and isinstance(config, dict):
                return data
        except (ValueError, OSError, AttributeError):  # not JSON, unreadable, or not a mapping
            pass
        aside = self.path.with_name(f"{self.path.name}.damaged-{dt.datetime.now(dt.timezone.utc):%Y%m%dT%H%M%S}")
        self.path.rename(aside)
        report(f"{self.path}: damaged, moved to {aside.name}; the stages' outputs describe themselves and are kept")
        return {"created_utc": now_utc()}

    def save(self) -> None:
        self.data["updated_utc"] = now_utc()
        self.data["reenact"] = __version__
        self.data["packages"] = package_versions()
        write_json(self.path, self.data)

    def stage(self, name: str) -> dict[str, Any]:
        return self.data["stages"].get(name, {})

    def set_stage(self, name: str, **entry: Any) -> None:
        self.data["stages"][name] = entry
        self.save()
