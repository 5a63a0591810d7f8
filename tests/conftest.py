"""Shared fixtures: small synthetic clips written from scratch (video, NMEA, camera, scene)."""
from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pynmea2
import pytest
import yaml

from stages.geodesy import EnuFrame

ORIGIN = EnuFrame(47.3769, 8.5417, 408.0)
VIDEO_START = dt.datetime(2026, 5, 14, 9, 30, 0, tzinfo=dt.timezone.utc)
SAMPLE_VIDEOS = Path(__file__).resolve().parents[1] / "sample_videos"


@pytest.fixture(scope="session", autouse=True)
def own_path_library(tmp_path_factory):
    """The tests' runs grow a path library of their own, never the user's."""
    import os

    os.environ["REENACT_LIBRARY"] = str(tmp_path_factory.mktemp("library") / "path_library.sqlite")
    yield
    os.environ.pop("REENACT_LIBRARY", None)


def sample_clip_dirs() -> list[Path]:
    return sorted(p.parent for p in SAMPLE_VIDEOS.glob("*/scene.yaml"))


def pytest_collection_modifyitems(items):
    """Every test of one sample clip's run goes to the same xdist worker (``--dist loadgroup``),
    so each clip's pipeline runs once, the three side by side on the workers."""
    for item in items:
        clip = getattr(item, "callspec", None) and item.callspec.params.get("pipeline_run")
        if clip is not None:
            item.add_marker(pytest.mark.xdist_group(name=clip.name))


@pytest.fixture(scope="session", params=sample_clip_dirs(), ids=lambda c: c.name)
def pipeline_run(request, tmp_path_factory):
    """One run of the whole pipeline per sample clip, shared by every test that reads it."""
    from pipeline.runner import run_pipeline

    clip = request.param
    return clip, run_pipeline(clip, tmp_path_factory.mktemp(clip.name), None, False, True, lambda line: None)


def write_video(path: Path, frames: int = 30, fps: float = 30.0, size=(160, 96)) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 255, (size[1], size[0] * 4, 3), dtype=np.uint8)
    for i in range(frames):
        writer.write(np.ascontiguousarray(texture[:, 2 * i : 2 * i + size[0]]))
    writer.release()
    return path


def _dm(value: float, width: int) -> tuple[str, str]:
    degrees = int(abs(value))
    minutes = (abs(value) - degrees) * 60
    return f"{degrees:0{width}d}{minutes:08.5f}"


def nmea_epoch(utc: dt.datetime, lat: float, lon: float, alt: float, hdop=1.0, speed_m_s=0.0, course=0.0, quality=1):
    """An RMC and a GGA sentence (with checksums) for one fix."""
    time = utc.strftime("%H%M%S.") + f"{utc.microsecond // 10000:02d}"
    ns, ew = ("N" if lat >= 0 else "S"), ("E" if lon >= 0 else "W")
    lat_s, lon_s = _dm(lat, 2), _dm(lon, 3)
    status = "A" if quality > 0 else "V"
    rmc = pynmea2.RMC("GP", "RMC", (time, status, lat_s, ns, lon_s, ew, f"{speed_m_s / 0.514444:.2f}",
                                    f"{course:.1f}", utc.strftime("%d%m%y"), "", "", "A"))  # fmt: skip
    gga = pynmea2.GGA("GP", "GGA", (time, lat_s, ns, lon_s, ew, str(quality), "08", f"{hdop:.1f}",
                                    f"{alt:.2f}", "M", "0.0", "M", "", ""))  # fmt: skip
    return [str(rmc), str(gga)]


def write_nmea(path: Path, t_s: np.ndarray, e: np.ndarray, n: np.ndarray, start=VIDEO_START, extra_lines=()) -> Path:
    lat, lon, alt = ORIGIN.to_geodetic(e, n, np.zeros_like(e))
    lines = []
    for t, la, lo, al in zip(t_s, lat, lon, alt):
        lines += nmea_epoch(start + dt.timedelta(seconds=float(t)), la, lo, al)
    path.write_text("\n".join([*lines, *extra_lines]) + "\n")
    return path


def build_clip(clip: Path, frames=30, gps_t_s=None, gps_lines=None, scene_extra=None, camera_extra=None, video=True) -> Path:
    """A small clip folder: video, NMEA log, camera file and scene; keywords change one ingredient."""
    clip.mkdir(parents=True)
    if video:
        write_video(clip / "video.mp4", frames=frames)
    t_s = np.arange(-1.0, frames / 30 + 1.0, 0.5) if gps_t_s is None else np.asarray(gps_t_s, float)
    if gps_lines is None:
        write_nmea(clip / "gps.nmea", t_s, 5.0 * t_s, 0.5 * t_s)
    else:
        (clip / "gps.nmea").write_text("\n".join(gps_lines) + "\n")
    camera = {"width": 160, "height": 96, "model": "PINHOLE", "fx": 120.0, "fy": 120.0, "cx": 80.0, "cy": 48.0,
              "mount": {"position_m": [1.8, 0.0, 1.3], "rpy_deg": [0.0, 3.0, 0.0]},
              "gps_antenna_m": [1.2, 0.0, 1.4], **(camera_extra or {})}  # fmt: skip
    (clip / "camera.yaml").write_text(yaml.safe_dump(camera))
    scene = {"name": clip.name, "gps": "gps.nmea", "camera": "camera.yaml", "video_start_utc": VIDEO_START.isoformat(),
             "origin": {"lat": ORIGIN.lat, "lon": ORIGIN.lon, "alt": ORIGIN.alt}}  # fmt: skip
    if video:
        scene["video"] = "video.mp4"
    scene.update(scene_extra or {})
    (clip / "scene.yaml").write_text(yaml.safe_dump(scene, sort_keys=False))
    return clip


@pytest.fixture
def make_clip(tmp_path):
    """Build a small clip folder in the test's folder (see :func:`build_clip`)."""

    def make(name="tiny", **ingredients):
        return build_clip(tmp_path / name, **ingredients)

    return make


@dataclass
class CliResult:
    code: int
    out: str
    err: str

    @property
    def lines(self) -> list[str]:
        return [line for line in (self.out + self.err).splitlines() if line.strip()]


@pytest.fixture
def cli(capsys):
    """``reenact`` in-process: ``cli("run", clip, "--out", out)`` returns the exit code and output."""
    from pipeline.cli import main

    def invoke(*args) -> CliResult:
        capsys.readouterr()
        code = main([str(a) for a in args])
        captured = capsys.readouterr()
        return CliResult(code, captured.out, captured.err)

    return invoke


def assert_clean_failure(result: CliResult, *fragments: str, code: int = 2) -> str:
    """One line on the terminal, exit ``code``, no traceback; the line holds every fragment."""
    assert result.code == code, (result.code, result.lines)
    assert len(result.lines) == 1, result.lines
    assert "Traceback" not in result.err
    for fragment in fragments:
        assert fragment in result.lines[0], result.lines[0]
    return result.lines[0]
