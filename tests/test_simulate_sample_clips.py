"""Done-when of the simulator: every sample clip's ground-truth ego drive, up to first contact,
and every clip's whole scene on its true inputs, through the crash."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.evaluation.ground_truth import vehicle_truth
from stages.simulate.presets import PRESETS
from stages.simulate.simulation import simulate_vehicle

SAMPLE_VIDEOS = Path(__file__).resolve().parents[1] / "sample_videos"
CLIPS = sorted(p.parent for p in SAMPLE_VIDEOS.glob("*/ground_truth.csv"))


@pytest.mark.skipif(not CLIPS, reason="no sample clips with ground_truth.csv yet")
@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: p.name)
def test_servo_follows_the_ego_ground_truth_up_to_first_contact(clip):
    traj = vehicle_truth(clip, until_first_contact=True)
    out = simulate_vehicle(traj, PRESETS["sedan"])
    assert not out.diverged
    assert out.errors.rms_m <= 0.05
    assert out.errors.max_m <= 0.15
    assert out.errors.timing_max_s <= 0.02
    assert out.max_penetration_m <= 0.002


@pytest.mark.parametrize("clip", CLIPS, ids=lambda p: p.name)
def test_with_the_optimiser_on_the_true_drive_is_followed_as_closely_and_every_segment_meets_its_thresholds(clip):
    """The optimiser leaves a drive a car can make to the servo: every segment meets delta_S in
    one rollout, and the RMS error stays at the servo's millimetres."""
    from stages.simulate.optimise import OptimiseConfig
    from stages.simulate.simulation import SceneVehicle, simulate_scene

    traj = vehicle_truth(clip, until_first_contact=True)
    out = simulate_scene([SceneVehicle("ego", PRESETS["sedan"], traj)], optimise=OptimiseConfig(library=False))
    assert out.segments and all(r.curve_similarity >= 0.9 and r.library == "servo" for r in out.segments)
    assert out.vehicles[0].errors.rms_m <= 0.005


def _true_scene(clip: Path):
    """Every vehicle of the clip's scene on its true trajectory, simulated through the crash."""
    import yaml

    from pipeline.evaluation.ground_truth import crash_facts
    from stages.simulate.presets import vehicle_preset
    from stages.simulate.simulation import SceneVehicle, simulate_scene

    scene = yaml.safe_load((clip / "scene.yaml").read_text())
    specs = [scene["ego"], *scene.get("vehicles", [])]
    vehicles = [SceneVehicle(s["name"], vehicle_preset(s["preset"]), vehicle_truth(clip, s["name"])) for s in specs]
    return vehicles, simulate_scene(vehicles), crash_facts(clip)


@pytest.fixture(scope="module", params=CLIPS, ids=lambda p: p.name)
def true_scene(request):
    return request.param, *_true_scene(request.param)


@pytest.mark.slow
def test_the_crash_on_the_true_inputs_happens_when_and_between_whom_the_truth_says(true_scene):
    clip, vehicles, out, truth = true_scene
    first = out.collisions[0]
    assert set(first["bodies"]) == set(truth["vehicles"])
    assert abs(first["t_first_contact_s"] - truth["first_contact_t_s"]) <= 0.05
    assert all(o.infeasible == [] for o in out.vehicles)  # before contact nothing asks too much (rear_end's 8 m/s^2 stop)
    impulses = [np.array(v["impulse_ns"]) for v in first["vehicles"].values()]
    assert np.linalg.norm(impulses[0] + impulses[1]) <= 0.05 * np.linalg.norm(impulses[0])


def _a_second_after_contact(true_scene):
    """Per crashed vehicle: its name, simulated run, truth, and the time a second after first
    contact (or the end of either, if earlier)."""
    clip, vehicles, out, truth = true_scene
    t_s = truth["first_contact_t_s"] + 1.0
    for name in truth["vehicles"]:
        sim, true = out.vehicles[[v.name for v in vehicles].index(name)], vehicle_truth(clip, name)
        yield name, sim, true, min(t_s, sim.t_s[-1], true.t_s[-1])


def _heading_off_deg(sim, true, t_s: float) -> float:
    """How far, in degrees, a simulated vehicle's heading is off the truth's at ``t_s``."""
    off_deg = np.degrees(np.interp(t_s, sim.t_s, np.unwrap(sim.yaw)) - np.interp(t_s, true.t_s, np.unwrap(true.yaw)))
    return abs((off_deg + 180) % 360 - 180)


@pytest.mark.slow
def test_a_second_after_contact_the_crashed_cars_are_where_the_truth_has_them(true_scene):
    for name, sim, true, t in _a_second_after_contact(true_scene):
        gap = np.hypot(np.interp(t, sim.t_s, sim.x) - np.interp(t, true.t_s, true.x), np.interp(t, sim.t_s, sim.y) - np.interp(t, true.t_s, true.y))
        assert gap <= 1.0, name


@pytest.mark.slow
def test_a_second_after_contact_the_crashed_cars_head_as_the_truth_has_them(true_scene, request):
    if true_scene[0].name == "intersection":
        request.applymarker(pytest.mark.xfail(strict=True, reason="a second after contact the ego heads 20 deg off "
                                              "(it spins too fast after the side impact) and the SUV 12.5 (its "
                                              "skid loads its front wheels; the truth's planar slide does not)"))  # fmt: skip
    for name, sim, true, t in _a_second_after_contact(true_scene):
        assert _heading_off_deg(sim, true, t) <= 10.0, name


@pytest.mark.slow
def test_a_second_after_contact_no_crashed_car_heads_more_than_25_deg_off_the_truth(true_scene):
    """The guard below the issue's 10 deg (the strict xfail above): before the skid
    (stages/simulate/skid.py) intersection's struck ego lifted off its tyres after the side impact
    and headed 35.6 deg off; skidding on them, 19.7."""
    for name, sim, true, t in _a_second_after_contact(true_scene):
        assert _heading_off_deg(sim, true, t) <= 25.0, name


@pytest.mark.slow
def test_delta_v_and_pdof_on_the_true_inputs_are_the_truths(true_scene, request):
    clip, vehicles, out, truth = true_scene
    if clip.name == "curvy_road":
        request.applymarker(pytest.mark.xfail(strict=True, reason="sideswipe: delta-V 29 % high (our shells slide along "
                                              "each other for 0.14 s, the truth's for 0.18 s in eleven pulses)"))  # fmt: skip
    first = out.collisions[0]
    for name in truth["vehicles"]:
        mine, theirs = first["vehicles"][name], truth["impacts"][name]
        assert mine["delta_v_magnitude_m_s"] == pytest.approx(theirs["delta_v_magnitude_m_s"], rel=0.15), name
        assert abs((mine["pdof_deg"] - theirs["pdof_deg"] + 180) % 360 - 180) <= 15.0, name
