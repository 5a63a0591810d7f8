"""Survey anchoring (stages/fuse/survey.py): the offset of SfM points, placed through a biased
path, from the scene's surveyed obstacles."""
from __future__ import annotations

import numpy as np
import pytest

from stages.fuse.survey import Landmarks, Placed, Search, anchor
from stages.scene import ObstacleSpec

BIAS_M = np.array([0.6, -0.9])
SEARCH = Search(search_m=3.0, kernel_m=0.2, min_support=5.0, distinct_m=1.0, max_runner_up=0.8, max_drift_m_s=0.1, drift_shuffles=19)


def street() -> list[ObstacleSpec]:
    """Parked cars along both kerbs of a north-bound street at irregular gaps, and two poles."""
    rng = np.random.default_rng(3)
    along = np.cumsum(rng.uniform(5.5, 9.0, 12))
    cars = [ObstacleSpec(name=f"car_{i}", position=(side * 4.6, float(y), 0.0), size=(4.7, 1.9, 1.5), yaw_deg=90.0)
            for i, (side, y) in enumerate((s, y) for s in (-1, 1) for y in along[::2] + (s > 0) * 2.0)]  # fmt: skip
    poles = [ObstacleSpec(name=f"pole_{i}", position=(6.3, y, 0.0), size=(0.2, 0.2, 6.0), shape="cylinder") for i, y in enumerate((13.0, 41.0))]
    return cars + poles


def road_facing_points(obstacles, per_obstacle: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Points on the side of each obstacle that faces the street's centre line, 0.4-1.4 m up,
    with 3 cm of noise: what a camera driving up the street triangulates (xy, height)."""
    xy, height = [], []
    for o in obstacles:
        side = -np.sign(o.position[0])
        if o.shape == "cylinder":
            face = np.column_stack([np.full(per_obstacle, o.position[0] + side * o.size[0] / 2), np.full(per_obstacle, o.position[1])])
        else:  # yaw 90: the length runs north, the width east-west
            along = rng.uniform(-o.size[0] / 2, o.size[0] / 2, per_obstacle)
            face = np.column_stack([np.full(per_obstacle, o.position[0] + side * o.size[1] / 2), o.position[1] + along])
        xy.append(face + rng.normal(0, 0.03, face.shape))
        height.append(rng.uniform(0.4, 1.4, per_obstacle))
    return np.concatenate(xy), np.concatenate(height)


def seen(xy: np.ndarray, height: np.ndarray, bias_m_s=(0.0, 0.0)) -> Placed:
    """The points as a car driving north at 10 m/s places them: each seen when level with it,
    off by the bias then, which drifts at ``bias_m_s`` from BIAS_M at 4 s."""
    t_s = xy[:, 1] / 10.0
    return Placed(xy + BIAS_M + np.outer(t_s - 4.0, bias_m_s), height, t_s)


def street_points(rng) -> tuple[np.ndarray, np.ndarray]:
    """Eight points on each obstacle's street side, and 400 on the road itself (which score nothing)."""
    xy, height = road_facing_points(street(), 8, rng)
    road = np.column_stack([rng.uniform(-3, 3, 400), rng.uniform(0, 90, 400)])
    return np.vstack([xy, road]), np.concatenate([height, np.zeros(400)])


def test_the_bias_of_the_path_is_found_from_points_on_parked_cars_and_poles():
    found = anchor(Landmarks.of(street()), seen(*street_points(np.random.default_rng(0))), SEARCH)
    assert found.applied
    np.testing.assert_allclose(found.at(np.array([4.0])), [BIAS_M], atol=0.05)
    np.testing.assert_allclose(found.drift_m_s, [0.0, 0.0], atol=0.015)  # the grid step is 0.01 m/s
    assert found.landmarks >= 10 and found.support > 3 * found.support_at_zero


def test_a_bias_that_wanders_over_the_clip_is_followed():
    """4 cm/s east and 3 cm/s south: 0.36 m apart at the ends of the 9 s street."""
    found = anchor(Landmarks.of(street()), seen(*street_points(np.random.default_rng(5)), bias_m_s=(0.04, -0.03)), SEARCH)
    assert found.applied
    np.testing.assert_allclose(found.drift_m_s, [0.04, -0.03], atol=0.015)
    for t_s, atol_m in ((1.0, 0.1), (4.0, 0.05), (8.0, 0.1)):  # best known in the middle
        np.testing.assert_allclose(found.at(np.array([t_s]))[0], BIAS_M + (t_s - 4.0) * np.array([0.04, -0.03]), atol=atol_m)


def test_no_drift_searched_gives_a_constant_offset():
    search = Search(**{**SEARCH.__dict__, "max_drift_m_s": 0.0})
    found = anchor(Landmarks.of(street()), seen(*street_points(np.random.default_rng(0))), search)
    assert found.applied and found.drift_m_s == (0.0, 0.0)
    np.testing.assert_allclose(found.offset_m, BIAS_M, atol=0.05)


def test_points_on_the_road_alone_give_no_anchor():
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(-6, 6, 500), rng.uniform(0, 90, 500)])
    found = anchor(Landmarks.of(street()), seen(xy, rng.uniform(-0.1, 0.1, 500)), SEARCH)
    assert not found.applied and found.offset_m == (0.0, 0.0)


def test_a_row_of_evenly_spaced_posts_is_ambiguous_along_the_row():
    """Posts 1.5 m apart fit the points at every multiple of 1.5 m along the row."""
    posts = [ObstacleSpec(name=f"post_{i}", position=(4.0, 1.5 * i, 0.0), size=(0.1, 0.1, 1.0), shape="cylinder") for i in range(30)]
    xy, height = road_facing_points(posts[2:-2], 3, np.random.default_rng(2))
    found = anchor(Landmarks.of(posts), seen(xy, height), SEARCH)
    assert found.status.startswith("ambiguous") and found.runner_up_ratio > 0.8


def test_one_corner_triangulated_many_times_does_not_outvote_several_landmarks():
    """Six poles with two points each (on the face the street sees) say BIAS_M; twenty copies of
    one corner of a parked car say an offset 1.2 m away. Counted point by point the corner would
    win, 20 to 12; each landmark counts as the root of its points, so the poles do."""
    poles = [ObstacleSpec(name=f"pole_{i}", position=(6.0, 12.0 * i, 0.0), size=(0.3, 0.3, 6.0), shape="cylinder") for i in range(6)]
    car = ObstacleSpec(name="car", position=(-4.6, 30.0, 0.0), size=(4.7, 1.9, 1.5), yaw_deg=90.0)
    face = 0.15 * np.array([[np.cos(a), np.sin(a)] for a in np.radians([140.0, 220.0])])
    on_poles = np.vstack([(6.0, 12.0 * i) + face for i in range(6)])
    corner = np.tile([[-3.65 + 1.2, 31.0]], (20, 1))  # the car's street face, seen 1.2 m further east
    xy = np.vstack([on_poles + BIAS_M, corner])
    placed = Placed(xy, np.full(len(xy), 1.0), xy[:, 1] / 10.0)
    found = anchor(Landmarks.of(poles + [car]), placed, Search(**{**SEARCH.__dict__, "min_support": 3.0, "max_drift_m_s": 0.0}))
    np.testing.assert_allclose(found.offset_m, BIAS_M, atol=0.05)


def test_a_handful_of_points_is_too_weak_to_move_the_path():
    obstacles = street()
    xy, height = road_facing_points(obstacles[:2], 2, np.random.default_rng(4))
    found = anchor(Landmarks.of(obstacles), seen(xy, height), SEARCH)
    assert found.status.startswith("weak")


def test_a_scene_without_obstacles_is_left_alone():
    found = anchor(Landmarks.of([]), Placed(np.zeros((5, 2)), np.ones(5), np.zeros(5)), SEARCH)
    assert found.status == "no obstacles" and not found.applied


@pytest.mark.parametrize(
    "point, expected_m",
    [((0.0, 3.0), 0.65), ((0.0, 2.35), 0.0), ((1.5, 0.0), 0.55), ((0.0, 0.0), 0.95)],
    ids=["beyond the front", "on the front", "beside", "at the centre"],
)
def test_distance_to_a_box_outline_inside_and_out(point, expected_m):
    """A 4.7 x 1.9 m car turned to face north: its front is 2.35 m north of its centre."""
    car = Landmarks.of([ObstacleSpec(name="car", position=(0.0, 0.0, 0.0), size=(4.7, 1.9, 1.5), yaw_deg=90.0)])
    assert car.surface_distance_m(np.array([point]), np.array([0]))[0] == pytest.approx(expected_m, abs=1e-9)


def test_distance_to_a_pole_is_from_its_surface():
    pole = Landmarks.of([ObstacleSpec(name="pole", position=(1.0, 1.0, 0.0), size=(0.4, 0.4, 6.0), shape="cylinder")])
    assert pole.surface_distance_m(np.array([[2.0, 1.0], [1.0, 1.0]]), np.array([0, 0])) == pytest.approx([0.8, 0.2])
