"""Shared SE(3)/Sim(3) maths: exponential map, exact interpolation, similarity alignment."""
import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from stages import geometry as g


def random_poses(rng, n):
    return g.pose(Rotation.random(n, random_state=rng).as_matrix(), rng.normal(0, 5, (n, 3)))


def test_exp_and_log_match_gtsam_pose3_expmap():
    rng = np.random.default_rng(0)
    xi = rng.normal(0, 1, (20, 6))
    xi[0, :3] = 0.0  # pure translation: the small-angle series
    ours = g.se3_exp(xi)
    for k in range(len(xi)):
        np.testing.assert_allclose(ours[k], gtsam.Pose3.Expmap(xi[k]).matrix(), atol=1e-9)
    np.testing.assert_allclose(g.se3_log(ours), xi, atol=1e-9)


def test_interpolation_hits_keyframes_and_follows_a_circular_arc_exactly():
    # a car on a circle of radius 20 m at constant speed: poses at 1 s keyframes
    radius_m, rate = 20.0, 0.3
    t_key = np.arange(0.0, 6.0)
    t = np.linspace(0.0, 5.0, 51)

    def on_circle(ts):
        yaw = rate * ts
        return g.pose(g.rotation_z(yaw), np.column_stack([radius_m * np.sin(yaw), radius_m * (1 - np.cos(yaw)), 0 * ts]))

    out = g.interpolate_poses(t_key, on_circle(t_key), t)
    np.testing.assert_allclose(out, on_circle(t), atol=1e-9)


def test_umeyama_recovers_a_similarity_and_never_mirrors():
    rng = np.random.default_rng(1)
    src = rng.normal(0, 10, (50, 3))
    rot = Rotation.random(random_state=rng).as_matrix()
    dst = 0.37 * src @ rot.T + [4.0, -2.0, 1.0]
    s, r, t = g.umeyama(src, dst)
    assert abs(s - 0.37) < 1e-9 and np.allclose(r, rot) and np.allclose(t, [4, -2, 1])
    s, r, _ = g.umeyama(src, dst * [1, 1, -1])  # a mirror image cannot be fitted by a rotation
    assert np.linalg.det(r) > 0


def test_invert_and_euler_angles():
    rng = np.random.default_rng(2)
    poses = random_poses(rng, 5)
    np.testing.assert_allclose(poses @ g.invert(poses), np.broadcast_to(np.eye(4), poses.shape), atol=1e-12)
    ypr = g.yaw_pitch_roll(g.rotation_z(np.array([0.5, -2.0])))
    np.testing.assert_allclose(ypr[:, 0], [0.5, -2.0])


def test_4dof_similarity_aligns_a_straight_track_without_rolling_it():
    src = np.column_stack([np.linspace(0, 50, 30), np.zeros(30), np.zeros(30)])  # collinear
    rot = g.rotation_z(np.array(2.5))
    dst = 3.0 * src @ rot.T + [10.0, 5.0, -1.0]
    s, r, t = g.similarity_4dof(src, dst)
    assert abs(s - 3.0) < 1e-9 and np.allclose(r, rot) and np.allclose(t, [10, 5, -1])


def test_level_rotation_takes_up_to_z():
    up = np.array([0.1, -0.2, 0.9])
    np.testing.assert_allclose(g.level_rotation(up) @ up / np.linalg.norm(up), [0, 0, 1], atol=1e-12)
