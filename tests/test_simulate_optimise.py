"""Trajectory optimisation (paper 4.2, figs. 7-8) and the path library search (4.3, eq. 3):
the target offsets, the similarity scores, where the optimiser beats the servo alone, and warm
runs served by the library."""
from __future__ import annotations

import multiprocessing
from dataclasses import replace

import numpy as np
import pytest

from sample_videos.stress import case_preset, hairpin, lane_change, stress_cases
from stages.simulate import similarity
from stages.simulate.library import PathLibrary
from stages.simulate.optimise import OptimiseConfig
from stages.simulate.target import Knots, smoothstep_blend, target_path
from stages.simulate.presets import vehicle_preset
from stages.simulate.simulation import SceneVehicle, simulate_scene
from stages.trajectory import from_positions

WET_SEDAN = vehicle_preset("sedan", {"tyre_friction": 0.5})


def straight(length_m: float = 100.0, speed_m_s: float = 10.0):
    t = np.arange(0, length_m / speed_m_s, 0.05)
    return from_positions(t, speed_m_s * t, np.zeros_like(t))


# -- the target's offsets ------------------------------------------------------------------------
def test_a_knot_moves_the_target_only_between_its_neighbours():
    knots_m = np.array([0.0, 10.0, 20.0, 30.0, 40.0])
    arc_m = np.linspace(-5, 45, 501)
    base = smoothstep_blend(arc_m, knots_m, np.array([0.0, 1.0, -1.0, 0.5, 0.0]))
    moved = smoothstep_blend(arc_m, knots_m, np.array([0.0, 1.0, -1.0, 2.0, 0.0]))
    changed = arc_m[np.abs(moved - base) > 1e-12]
    assert changed.min() > 20.0 and changed.max() < 40.0
    assert np.all(base[arc_m < 0] == 0.0)
    slope = np.gradient(base, arc_m)
    assert np.abs(slope[np.searchsorted(arc_m, knots_m[1:4])]).max() < 0.02  # flat at the knots: C1


def test_zero_offsets_leave_the_target_the_input_and_a_lateral_one_moves_it_sideways():
    path = straight()
    arc_m = path.x - path.x[0]
    zero = Knots.zeros(np.array([0.0, 50.0, 100.0]))
    assert target_path(path, arc_m, zero) is path
    left = target_path(path, arc_m, Knots(np.array([0.0, 10.0, 100.0]), np.array([[0.0, 0.5, 0.5], [0.0] * 3, [0.0] * 3])))
    inside = arc_m > 10.0
    assert np.allclose(left.y[inside], 0.5) and np.allclose(left.x, path.x)


# -- the scores --------------------------------------------------------------------------------
def errors(**values) -> similarity.SegmentErrors:
    base = dict(rms_m=0.0, max_m=0.0, timing_rms_s=0.0, end_distance_m=0.0, end_heading_rad=0.0, end_speed_ratio=1.0)
    return similarity.SegmentErrors(**{**base, **values})


def test_the_thresholds_of_0_9_read_as_a_tenth_of_each_tolerance():
    assert similarity.curve_similarity(errors(rms_m=0.105)) == pytest.approx(0.9, abs=0.001)
    for one in (dict(end_distance_m=0.105), dict(end_heading_rad=np.radians(3.0)), dict(end_speed_ratio=0.947)):
        assert similarity.transition_similarity(errors(**one)) == pytest.approx(0.9, abs=0.003)
    assert similarity.transition_similarity(errors(end_distance_m=0.1, end_speed_ratio=0.95)) < 0.85  # errors add up


def test_the_segment_errors_are_measured_at_the_inputs_own_times():
    target = straight(50.0)
    late = replace(target, x=target.x - 0.2)  # 0.2 m behind all along: 0.02 s at 10 m/s
    e = similarity.segment_errors(late, target)
    assert e.rms_m == pytest.approx(0.2) and e.timing_rms_s == pytest.approx(0.02) and e.end_speed_ratio == pytest.approx(1.0)


# -- the optimiser ----------------------------------------------------------------------------------
def test_where_the_servo_suffices_nothing_is_searched():
    out = simulate_scene([SceneVehicle("ego", vehicle_preset("sedan"), lane_change(30 / 3.6))], optimise=OptimiseConfig(library=False))
    assert out.segments and all(r.library == "servo" and r.rollouts == 0 and r.limit is None for r in out.segments)  # judged on its own run
    assert all(r.curve_similarity >= 0.9 for r in out.segments)


# -- the path library ---------------------------------------------------------------------------
def run_with_library(traj, preset, path, **settings):
    return simulate_scene([SceneVehicle("ego", preset, traj)], optimise=OptimiseConfig(library_path=str(path), **settings))


def cold_and_warm(tmp_path, **settings):
    """The hairpin on a wet road run twice on one library: (cold segments, warm segments, warm run)."""
    cold = run_with_library(hairpin(), WET_SEDAN, tmp_path / "library.sqlite", **settings)
    warm = run_with_library(hairpin(), WET_SEDAN, tmp_path / "library.sqlite", **settings)
    assert cold.library["revision_after"] > cold.library["revision_before"] == 0
    assert warm.library["revision_after"] == warm.library["revision_before"]  # a use is no change
    assert warm.vehicles[0].errors.max_m == pytest.approx(cold.vehicles[0].errors.max_m, abs=1e-6)
    searched = [r for r in cold.segments if r.library != "servo"]
    served = [r for r in warm.segments if r.library != "servo"]
    assert searched and sum(r.library == "hit" for r in served) >= 0.9 * len(served)
    return searched, served


@pytest.mark.slow  # 8-12 s: the fast lane's budget is 2 min
def test_a_second_run_is_served_by_the_library_the_first_one_filled(tmp_path):
    searched, served = cold_and_warm(tmp_path, rollouts_per_segment=6)
    assert sum(r.rollouts for r in served) < sum(r.rollouts for r in searched)


def _simulate_into(path: str, speed_kmh: float) -> int:
    out = run_with_library(lane_change(speed_kmh / 3.6), WET_SEDAN, path, rollouts_per_segment=6)  # the writes matter here
    return sum(r.library != "servo" for r in out.segments)


@pytest.mark.slow
def test_two_runs_at_once_on_one_library_both_land_every_entry(tmp_path):
    path = str(tmp_path / "library.sqlite")
    with multiprocessing.get_context("spawn").Pool(2) as pool:
        searched = pool.starmap(_simulate_into, [(path, 60.0), (path, 70.0)])
    assert min(searched) > 0
    assert PathLibrary(path).stats()["entries"] == sum(searched)


@pytest.mark.slow
@pytest.mark.parametrize("case", stress_cases(), ids=lambda c: c.name)
def test_on_the_stress_set_the_optimiser_halves_the_servos_worst_deviation_and_names_the_limit(case):
    """Every case asks for more than the car has (the ISO lane change at 60 km/h on a wet road
    8.8 m/s^2 of 4): the servo alone slides out or overshoots; the optimised targets keep the
    worst deviation under half, and a segment still below the similarity says which limit held it."""
    servo = simulate_scene([SceneVehicle("ego", case_preset(case), case.trajectory)]).vehicles[0]
    out = simulate_scene([SceneVehicle("ego", case_preset(case), case.trajectory)], optimise=OptimiseConfig(library=False))
    assert servo.errors.max_m > 1.0
    assert out.vehicles[0].errors.max_m <= 0.5 * servo.errors.max_m
    limit = "braking" if case.name.startswith("emergency_stop") else "lateral_grip"
    below = [r for r in out.segments if r.curve_similarity < 0.9]
    assert below and all(r.limit == limit for r in below)
    assert all(r.library == "off" for r in out.segments if r.library != "servo")


# -- the stage -------------------------------------------------------------------------------------
@pytest.mark.slow  # 8-12 s: the fast lane's budget is 2 min
def test_the_stage_writes_its_segments_and_records_the_library_it_read(cli, tmp_path, monkeypatch):
    """A lane change at 60 km/h, beyond a sedan's usable grip: segments.json says which segments
    were searched; run.json records the library's file and revision; a library grown since is a
    changed input (the stage runs again), an unchanged one is not."""
    from conftest import build_clip
    from stages.artifacts import read_json, write_table

    library = tmp_path / "library.sqlite"
    monkeypatch.setenv("REENACT_LIBRARY", str(library))
    clip = build_clip(tmp_path / "clip", video=False, gps_t_s=np.arange(0, 10.0))
    assert cli("--quiet", "run", clip, "--out", tmp_path / "run", "--until", "fuse").code == 0
    traj = lane_change(60 / 3.6)
    write_table(tmp_path / "drive.csv", {"t_s": traj.t_s, "x": traj.x, "y": traj.y})
    args = ("stage", "simulate", tmp_path / "run", "--set", f"trajectory={tmp_path / 'drive.csv'}",
            "--set", "optimise.rollouts_per_segment=4")  # fmt: skip
    assert cli(*args).code == 0
    segments = read_json(tmp_path / "run" / "simulate" / "segments.json")
    stats = read_json(tmp_path / "run" / "simulate" / "stats.json")
    assert [s["index"] for s in segments] == list(range(len(segments))) and stats["segments"]["segments"] == len(segments)
    searched = [s for s in segments if s["library"] != "servo"]
    assert searched and all(s["limit"] == "lateral_grip" for s in searched if s["curve_similarity"] < 0.9)
    assert all(k in segments[0]["errors"] for k in ("rms_m", "max_m", "timing_rms_s", "end_heading_rad", "end_speed_ratio"))
    record = read_json(tmp_path / "run" / "run.json")["stages"]["simulate"]
    assert record["outside"]["path_library"] == {"path": str(library.resolve()), "revision": 0}
    assert PathLibrary(library).revision == stats["path_library"]["revision_after"] > 0
    assert "unchanged" not in " ".join(cli(*args).lines)  # the library grew: simulate again
    assert "unchanged" in " ".join(cli(*args).lines)  # every segment a hit: nothing new
