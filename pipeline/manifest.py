"""The run manifest ``run.json``: inputs with sha256, resolved config, per-stage status, versions."""
from __future__ import annotations

import datetime as dt
import hashlib
import json
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from pipeline import __version__
from stages.artifacts import Run, read_json, to_jsonable, write_json

PACKAGES = (
    "numpy", "scipy", "opencv-python-headless", "pycolmap", "gtsam", "mujoco", "rerun-sdk",
    "pymap3d", "pynmea2", "gpxpy", "pydantic", "typer", "tqdm", "PyYAML",
)  # fmt: skip


def now_utc() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def fingerprint(*parts: Any) -> str:
    """A stable hash of JSON-able parts (configs, input hashes, upstream fingerprints)."""
    text = json.dumps(to_jsonable(parts), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def package_versions() -> dict[str, str]:
    found = {"python": platform.python_version(), "reenact": __version__}
    for name in PACKAGES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = "not installed"
    return found


class Manifest:
    """``run.json`` read on open, updated in memory, written atomically on every change."""

    def __init__(self, run: Run):
        self.path = run.root / Run.MANIFEST
        self.data: dict[str, Any] = read_json(self.path) if self.path.exists() else {"created_utc": now_utc()}
        self.data.setdefault("stages", {})

    @property
    def exists(self) -> bool:
        return self.path.exists()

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
