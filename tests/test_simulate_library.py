"""The path library (paper section 4.3, eq. 3): segment shapes, the eq. 3 lookup at its
boundaries, ranking, pruning, revisions, bad files, concurrent writers, and `reenact library`."""
from __future__ import annotations

import json
import math
import os
import sqlite3
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import assert_clean_failure
from stages.errors import InputError
from stages.simulate.library import PathLibrary, default_library_path
from stages.simulate.segment_shape import SHAPE_POINTS, STRAIGHT_BAND_RAD, SegmentShape, passes_eq3, shape_distance_m, shape_of

KEY = "sedan|flat"


def arc(radius_m: float, turn_rad: float, samples: int = 101, speed_m_s: float = 10.0, pose=(0.0, 0.0, 0.0)):
    """A circular arc from ``pose`` (x, y, heading), turning left for turn_rad > 0."""
    x0, y0, heading = pose
    phi = np.linspace(0.0, turn_rad, samples)
    side = math.copysign(1.0, turn_rad)
    local_x, local_y = radius_m * np.sin(np.abs(phi)), side * radius_m * (1 - np.cos(phi))
    c, s = math.cos(heading), math.sin(heading)
    length_m = radius_m * abs(turn_rad)
    t_s = np.linspace(0.0, length_m / speed_m_s, samples)
    return t_s, x0 + c * local_x - s * local_y, y0 + s * local_x + c * local_y, np.full(samples, speed_m_s)


def segment(speed_m_s=10.0, length_m=50.0, slope_rad=0.2, offset_m=0.0) -> SegmentShape:
    """A shape with the given start state; its points a line shifted sideways by offset_m."""
    points = np.column_stack([np.linspace(0.0, length_m, SHAPE_POINTS), np.full(SHAPE_POINTS, offset_m)])
    return SegmentShape(speed_m_s, length_m, slope_rad, points, length_m / max(speed_m_s, 1.0), speed_m_s)


@pytest.fixture
def library(tmp_path) -> PathLibrary:
    return PathLibrary(tmp_path / "library.sqlite")


# -- shapes -----------------------------------------------------------------------------------
def test_quarter_circle_has_half_its_turn_as_start_slope_and_its_arc_as_length():
    shape = shape_of(*arc(20.0, math.pi / 2))
    assert shape.start_slope_rad == pytest.approx(math.pi / 4, abs=math.radians(0.05))
    assert shape.length_m == pytest.approx(20.0 * math.pi / 2, rel=1e-3)
    assert shape.start_speed_m_s == shape.end_speed_m_s == 10.0
    assert shape.duration_s == pytest.approx(math.pi)


def test_shape_is_in_the_start_frame_whatever_the_pose():
    here = shape_of(*arc(20.0, math.pi / 2))
    there = shape_of(*arc(20.0, math.pi / 2, pose=(300.0, -40.0, 2.5)))
    assert here.points_xy_m.shape == (SHAPE_POINTS, 2)
    np.testing.assert_allclose(here.points_xy_m[0], [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(here.points_xy_m[-1], [20.0, 20.0], atol=0.02)  # a left turn ends at +y
    assert shape_distance_m(here, there) < 1e-9


def test_right_turn_has_negative_slope_and_a_straight_none():
    right = shape_of(*arc(20.0, -math.pi / 3))
    assert right.start_slope_rad == pytest.approx(-math.pi / 6, abs=math.radians(0.05))
    t_s = np.linspace(0.0, 5.0, 20)
    straight = shape_of(t_s, 3.0 + t_s * 6.0, 1.0 + t_s * 8.0, np.full(20, 10.0))
    assert straight.start_slope_rad == pytest.approx(0.0, abs=1e-12)
    assert straight.length_m == pytest.approx(50.0)


def test_shape_refuses_pieces_it_cannot_describe():
    with pytest.raises(ValueError, match="zero length"):
        shape_of([0.0, 1.0], [2.0, 2.0], [3.0, 3.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="one length"):
        shape_of([0.0, 1.0], [0.0, 1.0, 2.0], [0.0, 0.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="increase"):
        shape_of([0.0, 0.0], [0.0, 1.0], [0.0, 0.0], [1.0, 1.0])


def test_shape_distance_is_the_rms_of_point_distances():
    assert shape_distance_m(segment(offset_m=0.0), segment(offset_m=0.0)) == 0.0
    assert shape_distance_m(segment(offset_m=0.0), segment(offset_m=0.3)) == pytest.approx(0.3)


# -- eq. 3 ------------------------------------------------------------------------------------
FACTORS = (0.89, 0.91, 1.0, 1 / 0.91, 1 / 0.89)
PASSING = {0.91, 1.0, 1 / 0.91}


def test_eq3_returns_exactly_the_entries_whose_three_ratios_pass(library):
    query = segment(speed_m_s=10.0, length_m=50.0, slope_rad=0.2)
    expected = set()
    for fv in FACTORS:
        for fl in FACTORS:
            for ft in FACTORS + (-1.0,):  # -1: the same bend the other way
                entry_id = library.add(KEY, segment(10.0 * fv, 50.0 * fl, 0.2 * ft), {"f": [fv, fl, ft]}, 0.9)
                if fv in PASSING and fl in PASSING and ft in PASSING:
                    expected.add(entry_id)
    found = library.candidates(KEY, query, limit=1000)
    assert len(expected) == 27
    assert {entry.id for entry in found} == expected


def test_eq3_thresholds_are_the_callers(library):
    query = segment(speed_m_s=10.0, length_m=50.0, slope_rad=0.2)
    near = library.add(KEY, segment(10.0 * 0.96, 50.0, 0.2), {}, 0.9)
    library.add(KEY, segment(10.0 * 0.93, 50.0, 0.2), {}, 0.9)
    assert [e.id for e in library.candidates(KEY, query, delta_l=(0.95, 0.9, 0.9))] == [near]


def test_near_straight_segments_match_whatever_their_slopes_ratio_or_sign():
    inside = 0.5 * STRAIGHT_BAND_RAD
    assert passes_eq3(segment(slope_rad=inside), segment(slope_rad=-inside))
    assert passes_eq3(segment(slope_rad=inside), segment(slope_rad=0.0))
    assert not passes_eq3(segment(slope_rad=inside), segment(slope_rad=3 * STRAIGHT_BAND_RAD))
    assert not passes_eq3(segment(slope_rad=3 * STRAIGHT_BAND_RAD), segment(slope_rad=-3 * STRAIGHT_BAND_RAD))


def test_a_start_from_rest_matches_only_starts_from_rest(library):
    at_rest = library.add(KEY, segment(speed_m_s=0.0), {}, 0.9)
    library.add(KEY, segment(speed_m_s=0.5), {}, 0.9)
    assert [e.id for e in library.candidates(KEY, segment(speed_m_s=0.0))] == [at_rest]


def test_candidates_come_nearest_shape_first_up_to_the_limit(library):
    ids = {offset: library.add(KEY, segment(offset_m=offset), {"offset": offset}, 0.9) for offset in (0.3, 0.1, 0.2)}
    found = library.candidates(KEY, segment(offset_m=0.0))
    assert [e.id for e in found] == [ids[0.1], ids[0.2], ids[0.3]]
    assert [e.id for e in library.candidates(KEY, segment(offset_m=0.0), limit=2)] == [ids[0.1], ids[0.2]]


def test_entries_match_only_their_own_vehicle_key(library):
    sedan = library.add("sedan|flat", segment(), {}, 0.9)
    library.add("suv|flat", segment(), {}, 0.9)
    library.add("sedan|hill", segment(), {}, 0.9)
    assert [e.id for e in library.candidates("sedan|flat", segment())] == [sedan]
    assert library.candidates("van|flat", segment()) == []


def test_an_entry_comes_back_as_stored(library):
    shape = shape_of(*arc(20.0, math.pi / 2))
    params = {"k_p": 1.5, "lookahead_s": [0.1, 0.2], "note": "opaque"}
    library.add(KEY, shape, params, 0.87)
    (entry,) = library.candidates(KEY, shape)
    assert (entry.vehicle_key, entry.params, entry.similarity, entry.hits) == (KEY, params, 0.87, 0)
    assert entry.shape.start_slope_rad == shape.start_slope_rad and entry.shape.length_m == shape.length_m
    np.testing.assert_allclose(entry.shape.points_xy_m, shape.points_xy_m, atol=1e-5)  # float32 blob
    assert entry.created_utc.endswith("Z")


def test_record_hit_counts_and_a_vanished_entry_is_no_error(library):
    entry_id = library.add(KEY, segment(), {}, 0.9)
    library.record_hit(entry_id)
    library.record_hit(entry_id)
    library.record_hit(entry_id + 100)
    assert library.candidates(KEY, segment())[0].hits == 2
    assert library.stats()["hits_total"] == 2


# -- revision, prune, clear -------------------------------------------------------------------
def test_revision_counts_every_change_and_no_read_or_use(tmp_path):
    library = PathLibrary(tmp_path / "library.sqlite")
    assert library.revision == 0
    entry_id = library.add(KEY, segment(), {}, 0.9)
    library.record_hit(entry_id)
    library.candidates(KEY, segment())
    library.stats()
    assert library.revision == 1 and library.stats()["hits_total"] == 1
    library.prune()
    library.clear()
    assert PathLibrary(tmp_path / "library.sqlite").revision == 3  # kept in the file


def test_prune_removes_near_duplicates_and_keeps_the_best(library):
    best = library.add(KEY, segment(offset_m=0.00), {}, 0.95)
    library.add(KEY, segment(offset_m=0.01), {}, 0.90)
    library.add(KEY, segment(speed_m_s=10.1, offset_m=0.02), {}, 0.80)
    distinct_shape = library.add(KEY, segment(offset_m=0.5), {}, 0.90)
    distinct_speed = library.add(KEY, segment(speed_m_s=9.5), {}, 0.90)  # 0.95 < the strict 0.97
    other_key = library.add("suv|flat", segment(offset_m=0.01), {}, 0.90)
    assert library.prune(shape_tolerance_m=0.05) == 2
    left = {e.id for key in (KEY, "suv|flat") for e in library.candidates(key, segment(), limit=100)}
    assert left == {best, distinct_shape, distinct_speed, other_key}


def test_prune_breaks_a_similarity_tie_by_hits(library):
    library.add(KEY, segment(offset_m=0.0), {}, 0.9)
    used = library.add(KEY, segment(offset_m=0.01), {}, 0.9)
    library.record_hit(used)
    assert library.prune() == 1
    assert [e.id for e in library.candidates(KEY, segment())] == [used]


def test_prune_does_not_follow_a_chain_of_small_differences(library):
    ids = [library.add(KEY, segment(offset_m=0.03 * i), {}, 0.9 - 0.01 * i) for i in range(4)]
    assert library.prune(shape_tolerance_m=0.05) == 2  # 0.03 and 0.09 go: each near a kept one
    assert {e.id for e in library.candidates(KEY, segment(), limit=10)} == {ids[0], ids[2]}


def test_clear_empties_and_says_how_many(library):
    for offset in (0.0, 1.0, 2.0):
        library.add(KEY, segment(offset_m=offset), {}, 0.9)
    assert library.clear() == 3
    assert library.stats()["entries"] == 0
    assert library.clear() == 0


def test_stats_counts_entries_keys_and_hits(library):
    first = library.add("a", segment(), {}, 0.9)
    library.add("a", segment(offset_m=1.0), {}, 0.9)
    library.add("b", segment(), {}, 0.9)
    library.record_hit(first)
    stats = library.stats()
    assert (stats["entries"], stats["vehicle_keys"], stats["hits_total"], stats["entries_hit"]) == (3, 2, 1, 1)
    assert stats["revision"] == 3 and stats["file_size_bytes"] > 0


# -- bad files --------------------------------------------------------------------------------
def test_a_file_that_is_not_sqlite_is_one_input_error_naming_it(tmp_path):
    bad = tmp_path / "notes.sqlite"
    bad.write_text("these are my notes, not a database\n" * 20)
    with pytest.raises(InputError, match="not a usable path library") as caught:
        PathLibrary(bad)
    assert caught.value.path == bad
    assert bad.read_text().startswith("these are my notes")  # left as it was


def test_another_programs_sqlite_file_is_refused(tmp_path):
    foreign = tmp_path / "other.sqlite"
    with sqlite3.connect(foreign) as db:
        db.execute("CREATE TABLE photos (id INTEGER)")
    with pytest.raises(InputError, match="another program") as caught:
        PathLibrary(foreign)
    assert caught.value.path == foreign


def test_a_newer_schema_version_is_refused(tmp_path):
    path = tmp_path / "library.sqlite"
    PathLibrary(path)
    with sqlite3.connect(path) as db:
        db.execute("PRAGMA user_version = 99")
    with pytest.raises(InputError, match="schema version 99"):
        PathLibrary(path)


def test_a_truncated_library_is_an_input_error_not_a_crash(tmp_path):
    path = tmp_path / "library.sqlite"
    library = PathLibrary(path)
    for i in range(300):
        library.add(KEY, segment(offset_m=float(i)), {"i": i, "pad": "x" * 200}, 0.9)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError) as caught:
        PathLibrary(path).candidates(KEY, segment(), limit=1000)
    assert caught.value.path == path


def test_default_path_is_in_the_cache_folder_unless_overridden(monkeypatch, tmp_path):
    monkeypatch.delenv("REENACT_LIBRARY", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert default_library_path() == tmp_path / "cache" / "reenact" / "path_library.sqlite"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")  # the XDG spec says: ignore it
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_library_path() == tmp_path / "home" / ".cache" / "reenact" / "path_library.sqlite"
    monkeypatch.setenv("REENACT_LIBRARY", str(tmp_path / "mine.sqlite"))
    assert default_library_path() == tmp_path / "mine.sqlite"


def test_the_library_is_created_with_its_folder_in_wal_mode(tmp_path):
    path = tmp_path / "deep" / "er" / "library.sqlite"
    PathLibrary(path)
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        indexes = {row[1] for row in db.execute("PRAGMA index_list(segments)")}
        columns = [row[2] for row in db.execute("PRAGMA index_info(segments_eq3)")]
    assert "segments_eq3" in indexes
    assert columns == ["vehicle_key", "start_speed_m_s", "length_m"]


# -- several runs at once ---------------------------------------------------------------------
WRITER = textwrap.dedent(
    """
    import json, sys, time
    from pathlib import Path
    from test_simulate_library import segment
    from stages.simulate.library import PathLibrary

    path, worker, count, go = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), Path(sys.argv[4])
    library = PathLibrary(path)
    (go.parent / f"ready-{worker}").touch()
    while not go.exists():
        time.sleep(0.005)
    start = time.time()
    ids = [library.add("key", segment(offset_m=worker + i / 1000), {"worker": worker, "i": i}, 0.9)
           for i in range(count)]
    print(json.dumps({"ids": ids, "start": start, "end": time.time()}))
    """
)


def test_four_processes_adding_at_once_lose_nothing(tmp_path):
    path, go, workers, count = tmp_path / "shared.sqlite", tmp_path / "go", 4, 200
    tests_dir = Path(__file__).parent
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", WRITER, str(path), str(w), str(count), str(go)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tests_dir.parent,
            env={**os.environ, "PYTHONPATH": f"{tests_dir.parent}:{tests_dir}"},
        )
        for w in range(workers)
    ]
    deadline = time.monotonic() + 120
    while len(list(tmp_path.glob("ready-*"))) < workers and time.monotonic() < deadline:
        if any(proc.poll() is not None for proc in procs):
            break  # one failed before writing: its error is reported below
        time.sleep(0.01)
    go.touch()  # every writer opened the file (and raced to create it); now all write at once
    reports = []
    for proc in procs:
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
        reports.append(json.loads(out))
    library = PathLibrary(path)
    assert library.stats()["entries"] == workers * count
    assert library.revision == workers * count  # one transaction per add, none lost
    ids_by_worker = [report["ids"] for report in reports]
    assert len({i for ids in ids_by_worker for i in ids}) == workers * count
    assert max(r["start"] for r in reports) < min(r["end"] for r in reports)  # they did overlap
    owner = {i: w for w, ids in enumerate(ids_by_worker) for i in ids}
    switches = sum(owner[i] != owner[i + 1] for i in range(1, workers * count))
    assert switches > workers  # and their transactions interleaved, not ran one after another
    stored = {(e.params["worker"], e.params["i"]) for e in library.candidates("key", segment(), limit=10_000)}
    assert stored == {(w, i) for w in range(workers) for i in range(count)}


# -- the command ------------------------------------------------------------------------------
def test_library_commands_report_and_change_the_file(cli, tmp_path):
    path = tmp_path / "library.sqlite"
    library = PathLibrary(path)
    library.record_hit(library.add(KEY, segment(offset_m=0.0), {}, 0.95))
    library.add(KEY, segment(offset_m=0.01), {}, 0.9)
    library.add("suv|flat", segment(), {}, 0.9)
    stats = cli("library", "stats", "--path", path)
    assert stats.code == 0
    assert {"entries: 3", "vehicle keys: 2", "hits: 1 (on 1 entries)", "revision: 3"} <= set(stats.lines)
    pruned = cli("library", "prune", "--path", path, "--tolerance-m", "0.05")
    assert (pruned.code, pruned.lines) == (0, ["removed 1 near-duplicate entries"])
    cleared = cli("library", "clear", "--path", path)
    assert (cleared.code, cleared.lines) == (0, ["removed 2 entries"])
    assert "entries: 0" in cli("library", "stats", "--path", path).lines


def test_library_commands_use_the_default_path_and_do_not_create_it(cli, tmp_path, monkeypatch):
    monkeypatch.setenv("REENACT_LIBRARY", str(tmp_path / "nowhere.sqlite"))
    result = cli("library", "stats")
    assert result.code == 0 and "entries: 0" in result.lines
    assert cli("library", "clear").lines == ["removed 0 entries"]
    assert not (tmp_path / "nowhere.sqlite").exists()


def test_library_command_on_a_bad_file_is_one_error_line(cli, tmp_path):
    bad = tmp_path / "notes.txt"
    bad.write_text("not a database\n" * 20)
    assert_clean_failure(cli("library", "stats", "--path", bad), "reenact: error:", str(bad), "path library")
    assert_clean_failure(cli("library", "prune", "--path", tmp_path / "missing.sqlite"), "missing.sqlite", "no such")


@pytest.mark.parametrize("command", [[], ["stats"], ["prune"], ["clear"]])
def test_library_help_is_available(cli, command):
    result = cli("library", *command, "--help")
    assert result.code == 0 and "Usage: reenact library" in result.out
