"""The benchmark's report: BENCHMARKS.md names the run it comes from and holds every figure."""
from __future__ import annotations

from pipeline.bench import format_markdown

REPORT = {
    "created_utc": "2026-12-15T06:00:00+00:00",
    "commit": "abc1234",
    "machine": {"cpus": 2, "platform": "Linux-x86_64"},
    "clips": {
        "intersection": {"track": {"klt_frames_per_s": 140.0}, "sfm": {"klt_incremental.s_per_keyframe": 0.43}},
        "curvy_road": {"track": {"klt_frames_per_s": 102.5}},
    },
}


def test_the_report_names_its_commit_machine_and_date():
    text = format_markdown(REPORT)
    assert "commit `abc1234`" in text and "2 CPUs" in text and "2026-12-15" in text


def test_the_report_has_a_table_per_section_with_a_column_per_clip():
    lines = format_markdown(REPORT).splitlines()
    assert "| figure | intersection | curvy_road |" in lines
    assert "| klt_frames_per_s | 140 | 102.5 |" in lines
    assert "| klt_incremental.s_per_keyframe | 0.43 |  |" in lines  # a figure a clip lacks stays empty
