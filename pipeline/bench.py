"""``reenact bench``: figures for every stage on the sample clips, printed and written as JSON.

Each benchmark section is a function ``(clip_dir, run) -> dict`` of figures for one clip; later
stages add their sections to :data:`SECTIONS`. Figures are measured in one process, one after
another, so ratios between them are comparable; absolute times depend on the (shared) machine.
"""
from __future__ import annotations

import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable

from pipeline.config import SCENE_FILE, stage_config_from
from pipeline.manifest import Manifest, now_utc, package_versions
from pipeline.registry import BY_NAME, STAGES
from pipeline.runner import prepare_run, run_stage
from stages.artifacts import Run, atomic_path, read_frame_times, read_keyframe_poses, write_json
from stages.errors import InputError
from pipeline.evaluation import fuse as fuse_bench
from stages.gps import read_gps
from pipeline.evaluation import crash as crash_bench
from pipeline.evaluation import optimise as optimise_bench
from pipeline.evaluation import simulate as simulate_bench
from pipeline.evaluation.ground_truth import camera_truth, vehicle_truth
from pipeline.evaluation.poses import pose_errors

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


def bench_track(clip: Path, run: Run) -> dict:
    """KLT throughput (tracking alone and the whole stage with decoding) and track quality."""
    run_stage(run, BY_NAME["track"], BY_NAME["track"].config(), True, lambda line: None)
    stats = run.read_json("track", "stats.json")
    keys = ("klt_frames_per_s", "stage_frames_per_s", "features_mean", "mean_track_length_frames", "fb_rejected_fraction")
    return {k: stats[k] for k in keys}


SFM_VARIANTS = [("sift", "incremental"), ("sift", "global"), ("klt", "global"), ("klt", "incremental")]
"""The default (KLT, incremental) runs last, so the stages after sfm read its artifacts."""


def bench_sfm(clip: Path, run: Run) -> dict:
    """Seconds per keyframe and accuracy against the camera ground truth, per matcher and mapper."""
    truth = camera_truth(clip).world_from_cam
    figures = {}
    for matcher, mapper in SFM_VARIANTS:
        config = BY_NAME["sfm"].config(matcher=matcher, mapper=mapper)
        run_stage(run, BY_NAME["sfm"], config, True, lambda line: None)
        stats = run.read_json("sfm", "stats.json")
        error = pose_errors(read_keyframe_poses(run), truth)
        figures[f"{matcher}_{mapper}"] = {
            "keyframes": stats["keyframes"],
            "registered_fraction": stats["registered_fraction"],
            "s_per_keyframe": stats["seconds_per_keyframe"],
            "centre_rms_pct_path": 100 * error.centre_rms_fraction_of_path,
            "rotation_rms_deg": error.rotation_rms_deg,
        }
    return flatten(figures)


def bench_fuse(clip: Path, run: Run) -> dict:
    """ATE, RPE(1 s), yaw and speed errors of GPS only, SfM + Sim3 only and fused; fusion time."""
    return flatten(fuse_bench.bench(clip, run))


def bench_simulate(clip: Path, run: Run) -> dict:
    """PD servo vs Stanley on the clip's true ego path up to first contact; real-time factor."""
    figures = simulate_bench.bench({clip.name: vehicle_truth(clip, until_first_contact=True)})
    row = figures.pop("trajectories")[clip.name]
    return {**row, **{k: v for k, v in figures.items() if k not in ("preset",)}}


def bench_crash(clip: Path, run: Run) -> dict:
    """The whole scene simulated on the fused ego trajectory: the crash against the clip's truth."""
    for stage, force in (("fuse", False), ("simulate", True)):
        config = stage_config_from(stage, {}, clip / SCENE_FILE)
        _, wall_s = timed(run_stage, run, BY_NAME[stage], config, force, lambda line: None)
    return {"simulate_wall_s": wall_s, **flatten(crash_bench.crash_errors(clip, run))}


def bench_compare(clip: Path, run: Run) -> dict:
    """The compare stage on the crash section's run: its wall time against the clip's duration
    and the recording's size."""
    config = stage_config_from("compare", {}, clip / SCENE_FILE)
    _, wall_s = timed(run_stage, run, BY_NAME["compare"], config, True, lambda line: None)
    stats, frame_t_s = run.read_json("compare", "stats.json"), read_frame_times(run)
    return {
        "compare_wall_s": wall_s,
        "wall_over_clip": wall_s / float(frame_t_s[-1] - frame_t_s[0]),
        "recording_mb": stats["recording_bytes"] / 1e6,
        "video_frames": stats["video_frames"],
    }


RUN_VARIANTS = {"klt": {}, "sift": {"sfm": {"matcher": "sift"}}}
"""The whole run as ``reenact run`` makes it, and with COLMAP's SIFT path on the same keyframes."""


def bench_run(clip: Path, run: Run) -> dict:
    """Every stage's wall time in a fresh run folder, and the whole run over the clip's duration."""
    figures = {}
    for variant, fields in RUN_VARIANTS.items():
        with tempfile.TemporaryDirectory(prefix="reenact-bench-run-") as tmp:
            start = time.perf_counter()
            fresh = prepare_run(clip, Path(tmp) / clip.name, quiet=True)
            walls, resolved = {}, Manifest(fresh).data["config"]  # the scene's settings, as `reenact run` reads them
            for spec in STAGES:
                config = stage_config_from(spec.name, resolved[spec.name] | fields.get(spec.name, {}), fresh.root / Run.MANIFEST)
                _, walls[f"{spec.name}_s"] = timed(run_stage, fresh, spec, config, True, lambda line: None)
            run_s = time.perf_counter() - start
            frame_t_s = read_frame_times(fresh)
        figures[variant] = {**walls, "run_s": run_s, "run_over_clip": run_s / float(frame_t_s[-1] - frame_t_s[0])}
    return flatten(figures)


def flatten(figures: dict, prefix: str = "") -> dict:
    """Nested figures as one level of ``a.b`` keys."""
    out = {}
    for key, value in figures.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


SECTIONS: dict[str, Callable[[Path, Run], dict]] = {
    "ingest": bench_ingest,
    "track": bench_track,
    "sfm": bench_sfm,
    "fuse": bench_fuse,
    "simulate": bench_simulate,
    "crash": bench_crash,
    "compare": bench_compare,
    "run": bench_run,
}


def section_rows(rows: dict[str, dict[str, dict]]) -> dict[str, list[tuple[str, list[str]]]]:
    """Per section, its figures in order, each with one formatted cell per clip."""
    clips = list(rows)
    tables = {}
    for section in SECTIONS:
        figures = list(dict.fromkeys(k for clip in clips for k in rows[clip].get(section, {})))
        if figures:
            tables[section] = [(f, [_cell(rows[c].get(section, {}).get(f)) for c in clips]) for f in figures]
    return tables


def format_table(rows: dict[str, dict[str, dict]]) -> str:
    """One block per section: a line per figure, a column per clip."""
    lines = []
    for section, figures in section_rows(rows).items():
        width = max(len(f) for f, _ in figures)
        lines.append(f"== {section}")
        lines.append("  ".join(["figure".ljust(width)] + [c.rjust(14) for c in rows]))
        lines += ["  ".join([f.ljust(width)] + [c.rjust(14) for c in cells]) for f, cells in figures]
    return "\n".join(lines)


def format_markdown(report: dict) -> str:
    """BENCHMARKS.md: the figures of one run, with the commit, machine and date they belong to."""
    rows, machine = report["clips"], report["machine"]
    lines = [
        "# Benchmarks",
        "",
        f"Written by `reenact bench` on {report['created_utc']}, commit `{report['commit']}`, "
        f"{machine['cpus']} CPUs ({machine['platform']}). All figures come from this one run, one "
        "measurement after another in one process: compare within the run; the machine is shared, "
        "so absolute times are noisy. `outputs/bench/bench.json` has the same figures and the "
        "package versions.",
    ]
    for section, figures in section_rows(rows).items():
        lines += ["", f"## {section}", "", "| figure | " + " | ".join(rows) + " |", "|---" * (len(rows) + 1) + "|"]
        lines += [f"| {f} | " + " | ".join(cells) + " |" for f, cells in figures]
    lines += _row_table("scenes (sedans on generated streets, no video; simulated s over wall s, best of `runs`)", "scene", report.get("scenes", {}))
    lines += _row_table("stress set (sample_videos/stress.py; deviations in m from the input at its times; optimisation wall s over "
                        "the segments, cold on an empty library, warm on the same library again)", "case", report.get("stress", {}))  # fmt: skip
    return "\n".join(lines) + "\n"


def _row_table(title: str, key: str, rows: dict[str, dict]) -> list[str]:
    """A report-level table: a row per entry of ``rows``, a column per figure."""
    if not rows:
        return []
    figures = list(next(iter(rows.values())))
    lines = ["", f"## {title}", "", f"| {key} | " + " | ".join(figures) + " |", "|---" * (len(figures) + 1) + "|"]
    return lines + [f"| {name} | " + " | ".join(_cell(row[f]) for f in figures) + " |" for name, row in rows.items()]


def git_commit(root: Path = SAMPLE_VIDEOS.parent) -> str:
    """The commit the benchmark ran on, marked ``+changes`` when the work tree differs from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+changes" if dirty.stdout.strip() else "")


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "" if value is None else str(value)


def run_bench(clips: list[Path] | None, out: Path, quiet: bool, echo: Callable[[str], None]) -> dict:
    """Every section on every clip; figures to bench.json and BENCHMARKS.md (the sample clips'
    own, in sample_videos/, when no clips are given; else beside bench.json)."""
    custom_clips = bool(clips)
    clips = clips or sample_clips()
    if not clips:
        raise InputError(SAMPLE_VIDEOS, "no sample clips (folders with scene.yaml) to benchmark")
    rows: dict[str, dict[str, dict]] = {}
    commit = git_commit()  # the code measured is the code at the start
    # the scenes first, in a fresh process: after the clips' sfm runs the same scenes ran 15-20 % slower
    scenes = simulate_bench.bench_scenes()
    stress = optimise_bench.bench_stress()
    with tempfile.TemporaryDirectory(prefix="reenact-bench-") as tmp:
        for clip in clips:
            run = prepare_run(clip, Path(tmp) / clip.name, quiet=True)
            rows[clip.name] = {name: section(clip, run) for name, section in SECTIONS.items()}
    report = {
        "created_utc": now_utc(),
        "commit": commit,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "processor": platform.processor()},
        "packages": package_versions(),
        "clips": rows,
        "scenes": scenes,
        "stress": stress,
    }
    write_json(out / "bench.json", report)
    markdown = (out if custom_clips else SAMPLE_VIDEOS) / "BENCHMARKS.md"
    with atomic_path(markdown) as tmp:
        tmp.write_text(format_markdown(report))
    echo(format_table(rows))
    if not quiet:
        echo(f"written: {out / 'bench.json'}, {markdown}")
    return report
