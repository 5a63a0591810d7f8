"""Apparent slip of SfM keyframe steps (stages/fuse/slip.py): noise put back on the heading,
slides and a steady offset kept."""
import numpy as np

from stages import geometry
from stages.fuse import slip

SPEED_M_S, KEY_DT_S = 20.0, 0.1


def path_with_sideways_steps(sideways_m: np.ndarray, yaw_rate_rad_s: float = 0.0) -> np.ndarray:
    """Keyframe poses of a car at SPEED_M_S turning at yaw_rate_rad_s, each step displaced sideways
    by ``sideways_m`` (in the vehicle frame) from the chord a rolling car drives."""
    dyaw = yaw_rate_rad_s * KEY_DT_S
    chord = 2 * SPEED_M_S / yaw_rate_rad_s * np.sin(dyaw / 2) if yaw_rate_rad_s else SPEED_M_S * KEY_DT_S
    rel = geometry.pose(geometry.rotation_z(np.full(len(sideways_m), dyaw)), np.zeros((len(sideways_m), 3)))
    rel[:, 0, 3] = chord * np.cos(dyaw / 2) - sideways_m * np.sin(dyaw / 2)
    rel[:, 1, 3] = chord * np.sin(dyaw / 2) + sideways_m * np.cos(dyaw / 2)
    return geometry.chain(np.eye(4), rel)


def key_times(poses: np.ndarray) -> np.ndarray:
    return KEY_DT_S * np.arange(len(poses))


def test_a_rolling_car_on_an_arc_has_no_apparent_slip():
    poses = path_with_sideways_steps(np.zeros(60), yaw_rate_rad_s=0.3)
    found = slip.apparent_slip(key_times(poses), poses, min_speed_m_s=2.0)
    np.testing.assert_allclose(found.angle_rad, 0.0, atol=1e-9)


def test_sideways_noise_is_removed_and_a_slide_kept():
    rng = np.random.default_rng(0)
    step_m = SPEED_M_S * KEY_DT_S
    sideways = step_m * np.radians(0.4) * rng.standard_normal(90)
    sideways[80:] = step_m * np.tan(np.radians(20.0))  # pushed sideways after an impact
    poses = path_with_sideways_steps(sideways, yaw_rate_rad_s=0.1)
    found = slip.apparent_slip(key_times(poses), poses, min_speed_m_s=2.0)
    assert 0.25 < np.degrees(found.sigma_rad) < 0.6
    assert found.slide[80:].all() and not found.slide[:80].any()
    cleaned = slip.without_slip_noise(poses, found)
    after = slip.apparent_slip(key_times(cleaned), cleaned, min_speed_m_s=2.0)
    np.testing.assert_allclose(after.angle_rad[:80], found.median_rad, atol=1e-9)
    np.testing.assert_allclose(after.angle_rad[80:], found.angle_rad[80:], atol=1e-9)


def test_a_steady_offset_is_kept_as_the_median():
    """A camera yaw the mount calibration missed shows as a constant slip; it is not removed."""
    rng = np.random.default_rng(1)
    step_m = SPEED_M_S * KEY_DT_S
    poses = path_with_sideways_steps(step_m * np.tan(np.radians(1.0) + np.radians(0.2) * rng.standard_normal(50)))
    found = slip.apparent_slip(key_times(poses), poses, min_speed_m_s=2.0)
    assert abs(np.degrees(found.median_rad) - 1.0) < 0.1
    cleaned = slip.without_slip_noise(poses, found)
    travel = cleaned[-1, :2, 3] - cleaned[0, :2, 3]
    assert abs(np.degrees(np.arctan2(travel[1], travel[0])) - np.degrees(found.median_rad)) < 1e-6


def test_a_car_that_barely_moves_is_left_alone():
    poses = path_with_sideways_steps(np.zeros(5))
    assert slip.apparent_slip(key_times(poses), poses, min_speed_m_s=2.0) is None
