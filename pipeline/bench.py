"""``reenact bench``: figures for every stage on the sample clips, printed and written as JSON.

Each benchmark section is a function ``(clip_dir, run) -> dict`` of figures for one clip; later
stages add their sections to :data:`SECTIONS`. Figures are measured in one process, one after
another, so ratios between them are comparable; absolute times depend on the (shared) machine.
"""
from __future__ import annotations

import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Callable

from pipeline.config import SCENE_FILE
from pipeline.manifest import now_utc, package_versions
from pipeline.registry import BY_NAME
from pipeline.runner import prepare_run, run_stage
from pipeline.config import stage_config_from
from stages.artifacts import Run, write_json
from stages.errors import InputError
from stages.gps import read_gps

SAMPLE_VIDEOS = Path(__file__).resolve().parents[1] / "sample_videos"


def sample_clips(root: Path = SAMPLE_VIDEOS) -> list[Path]:
    return sorted(p.parent for p in root.glob(f"*/{SCENE_FILE}"))


def timed(fn: Callable, *args) -> tuple[object, float]:
    start = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - start


def bench_ingest(clip: Path, run: Run) -> dict:
    """Ingest wall time and throughput: frames scanned per second, GPS records parsed per second."""
    spec = BY_NAME["ingest"]
    config = stage_config_from("ingest", {}, clip / SCENE_FILE)
    _, wall_s = timed(run_stage, run, spec, config, True, lambda line: None)
    stats = run.read_json("ingest", "stats.json")
    log, gps_s = timed(read_gps, run.scene().gps)
    return {
        "ingest_wall_s": wall_s,
        "frames": stats["frames"],
        "frame_scan_fps": stats["frames"] / wall_s,
        "gps_format": stats["gps_format"],
        "gps_records": log.records,
        "gps_parse_records_per_s": log.records / gps_s,
        "gps_fixes": stats["gps_fixes"],
        "gps_rate_hz": stats["gps_rate_hz"],
    }


SECTIONS: dict[str, Callable[[Path, Run], dict]] = {"ingest": bench_ingest}


def format_table(rows: dict[str, dict[str, dict]]) -> str:
    lines = []
    for section in SECTIONS:
        columns = sorted({k for clip in rows.values() for k in clip.get(section, {})})
        if not columns:
            continue
        lines.append(f"== {section}")
        lines.append("  ".join(["clip".ljust(14)] + [c.rjust(max(10, len(c))) for c in columns]))
        for clip, sections in rows.items():
            cells = [_cell(sections.get(section, {}).get(c)).rjust(max(10, len(c))) for c in columns]
            lines.append("  ".join([clip.ljust(14)] + cells))
    return "\n".join(lines)


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "" if value is None else str(value)


def run_bench(clips: list[Path] | None, out: Path, quiet: bool, echo: Callable[[str], None]) -> dict:
    clips = clips or sample_clips()
    if not clips:
        raise InputError(SAMPLE_VIDEOS, "no sample clips (folders with scene.yaml) to benchmark")
    rows: dict[str, dict[str, dict]] = {}
    with tempfile.TemporaryDirectory(prefix="reenact-bench-") as tmp:
        for clip in clips:
            run = prepare_run(clip, Path(tmp) / clip.name, quiet=True)
            rows[clip.name] = {name: section(clip, run) for name, section in SECTIONS.items()}
    report = {
        "created_utc": now_utc(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor()},
        "packages": package_versions(),
        "clips": rows,
    }
    write_json(out / "bench.json", report)
    echo(format_table(rows))
    if not quiet:
        echo(f"written: {out / 'bench.json'}")
    return report
