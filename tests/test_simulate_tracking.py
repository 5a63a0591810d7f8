"""The simulated car is at the input's place at the input's time, with either controller."""
from __future__ import annotations

import numpy as np
import pytest

from stages.simulate import synthetic
from stages.simulate.presets import PRESETS
from stages.simulate.reference import sample_noise
from stages.simulate.simulation import simulate_vehicle
from stages.simulate.vehicle import max_bicycle_steer_rad
from stages.trajectory import Trajectory

SEDAN = PRESETS["sedan"]
DRIVES = {
    "straight 10 m/s": lambda: synthetic.straight(10.0, 5.0),
    "straight 30 m/s": lambda: synthetic.straight(30.0, 5.0),
    "20 m radius at 10 m/s": lambda: synthetic.circle(20.0, 10.0, 6.0),
    "S-curve 15 m radius at 8 m/s": lambda: synthetic.s_curve(15.0, 8.0, 10.0),
    "stop and go": lambda: synthetic.stop_and_go(),
    "coast-down": lambda: synthetic.coast_down(15.0, 8.0, 0.3),
    "40 s city drive": lambda: synthetic.city_drive(),
}


@pytest.mark.parametrize("controller", ["pd_servo", "stanley"])
@pytest.mark.parametrize("drive", DRIVES)
def test_follows_the_timed_position_within_a_few_centimetres(drive, controller):
    out = simulate_vehicle(DRIVES[drive](), SEDAN, controller)
    assert not out.diverged
    assert out.errors.rms_m <= 0.03
    assert out.errors.max_m <= 0.06
    assert out.errors.timing_max_s <= 0.01
    assert out.infeasible == []


def test_output_starts_with_the_lead_in_and_is_time_synchronised_with_the_input():
    traj = synthetic.straight(10.0, 2.0)
    out = simulate_vehicle(traj, SEDAN)
    assert out.t_s[out.input_start] == pytest.approx(traj.t_s[0], abs=1e-9)
    assert out.t_s[-1] == pytest.approx(traj.t_s[-1], abs=0.01)
    assert out.speed[0] == pytest.approx(0.0, abs=0.05)  # from rest
    assert out.speed[out.input_start] == pytest.approx(10.0, abs=0.05)


def test_wheels_sink_at_most_two_millimetres_at_30_m_s():
    out = simulate_vehicle(synthetic.straight(30.0, 4.0), SEDAN)
    assert 0.0 < out.max_penetration_m <= 0.002


def test_steering_stays_within_the_presets_angle_and_rate_limits():
    # a 4 m radius needs more lock than a sedan's 0.6 rad inner wheel gives (4.9 m turning radius)
    out = simulate_vehicle(synthetic.circle(4.0, 3.0, 4.0), SEDAN)
    limit = max_bicycle_steer_rad(SEDAN)
    assert np.abs(out.steer_rad).max() == pytest.approx(limit, rel=1e-6)  # it asks for the full lock...
    assert np.abs(out.steer_rad).max() <= limit + 1e-9  # ...and gets no more
    rate = np.abs(np.diff(out.steer_rad)) / np.diff(out.t_s)
    assert rate.max() <= SEDAN.max_steer_rate_rad_s + 1e-6
    assert any(issue.reason == "steering" for issue in out.infeasible)


def test_other_presets_follow_the_same_turn():
    for preset in ("suv", "van"):
        out = simulate_vehicle(synthetic.circle(25.0, 9.0, 5.0), PRESETS[preset])
        assert out.errors.rms_m <= 0.03, preset


def test_measurement_noise_is_smoothed_not_chased():
    clean = synthetic.s_curve(20.0, 8.0, 8.0)
    rng = np.random.default_rng(0)
    n = len(clean)
    noisy = Trajectory(clean.t_s, clean.x + rng.normal(0, 0.05, n), clean.y + rng.normal(0, 0.05, n),
                       clean.z, clean.yaw, clean.speed)  # fmt: skip
    assert sample_noise(noisy.x) == pytest.approx(0.05, rel=0.3)
    assert sample_noise(clean.x) < 1e-4  # a clean drive is tracked as given
    out = simulate_vehicle(noisy, SEDAN)
    x, y = np.interp(clean.t_s, out.t_s, out.x), np.interp(clean.t_s, out.t_s, out.y)
    assert np.sqrt(np.mean((x - clean.x) ** 2 + (y - clean.y) ** 2)) <= 0.03  # closer to the truth than the data


def test_at_speed_the_steering_stops_where_the_tyres_grip_ends():
    """A demand past the grip angle (atan(L mu g / v^2)) is held there; at a crawl the preset's
    own steering limit is the tighter one."""
    from stages.simulate.actuation import Actuation

    p = PRESETS["sedan"]
    actuation = Actuation([p], dt_s=0.01)
    for speed_m_s in (25.0, 2.0):
        memory = np.zeros((4, 1))
        for _ in range(200):  # past the steering rate limit
            steer = actuation.command(np.array([0.6]), np.zeros(1), np.zeros(1, bool), np.array([speed_m_s]), memory).steer_rad[0]
        grip_angle = np.arctan(p.wheelbase_m * p.tyre_friction * 9.81 / speed_m_s**2)
        assert steer == pytest.approx(min(grip_angle, max_bicycle_steer_rad(p)))


def test_a_raised_governor_share_lets_the_car_keep_its_speed_through_the_curve():
    from stages.simulate.actuation import STEER_SLOT, Actuation

    actuation = Actuation([PRESETS["sedan"]], dt_s=0.01)
    drive_n, speed = np.array([1000.0]), np.array([20.0])
    steer = np.array([0.06])  # v^2 tan(0.06) / L = 8.9 m/s^2, past the usable 0.8 mu g = 7.8

    def torque_nm(share: float) -> float:
        memory = np.zeros((4, 1))
        memory[STEER_SLOT] = steer  # already steered there: no rate limit in the way
        out = actuation.command(steer, drive_n, np.zeros(1, bool), speed, memory, governor_share=np.array([share]))
        assert out.steer_rad[0] == steer[0]
        return out.wheel_torque_nm[0]

    assert torque_nm(1.0) < 0  # brakes
    assert torque_nm(1.5) == pytest.approx(1000.0 * PRESETS["sedan"].wheel_radius_m)
