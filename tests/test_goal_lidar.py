"""MOS Goal building blocks: pseudo-lidar against hand-computed bins, seeded layouts with keep-outs."""

from __future__ import annotations

import numpy as np
import pytest

from mosdb.envs.goal.layout import GOAL_TASKS, keepouts, sample_goal, sample_layout
from mosdb.envs.goal.lidar import pseudo_lidar

BIN = 2 * np.pi / 16


def _yaw(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _lidar(robot_xy, yaw, points, starts=(0,)):
    origins = np.array([[*robot_xy, 0.1]])
    pts = np.column_stack([np.asarray(points, dtype=float), np.zeros(len(points))])
    return pseudo_lidar(origins, _yaw(yaw)[None], pts, np.array(starts))[0]


def test_object_dead_ahead_fills_its_bin_and_aliases_into_the_previous():
    # angle 0 is the start of bin 0: alias 0, so bin 15 gets (1 - 0) * reading and bin 1 gets 0.
    out = _lidar((0, 0), 0.0, [(1.5, 0.0)])[0]
    expected = np.zeros(16)
    expected[0] = expected[15] = (3 - 1.5) / 3
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_alias_splits_between_neighbours():
    angle, dist = 1.25 * BIN, 0.6  # a quarter into bin 1, reading 0.8
    out = _lidar((0, 0), 0.0, [(dist * np.cos(angle), dist * np.sin(angle))])[0]
    expected = np.zeros(16)
    expected[1], expected[2], expected[0] = 0.8, 0.25 * 0.8, 0.75 * 0.8
    np.testing.assert_allclose(out, expected, atol=1e-12)


def test_egocentric_frame_and_translation():
    # Robot at (1, 1) facing +y: an object 2 m further along +y is dead ahead (bin 0).
    out = _lidar((1, 1), np.pi / 2, [(1.0, 3.0)])[0]
    assert out[0] == pytest.approx(1 / 3) and out[15] == pytest.approx(1 / 3)
    # Same object seen by a robot facing +x: 90 degrees to its left, the start of bin 4.
    out = _lidar((1, 1), 0.0, [(1.0, 3.0)])[0]
    assert np.argmax(out) in (3, 4) and out[4] == pytest.approx(1 / 3)


def test_closest_object_wins_and_far_objects_read_zero():
    out = _lidar((0, 0), 0.0, [(2.0, 0.0), (1.0, 0.0), (0.0, -3.5)])[0]
    assert out[0] == pytest.approx(2 / 3)  # the nearer of the two ahead
    assert out[12] == 0.0 and out[11] == 0.0  # 3.5 m behind-right is out of range


def test_groups_and_robots_are_separate():
    origins = np.array([[0.0, 0.0, 0.1], [1.0, 0.0, 0.1]])
    rotations = np.stack([np.eye(3), _yaw(np.pi)])
    points = np.array([[1.5, 0.0, 0.0], [0.0, 1.5, 0.0], [0.5, 0.0, 0.0]])
    out = pseudo_lidar(origins, rotations, points, np.array([0, 1]))
    assert out.shape == (2, 2, 16)
    assert out[0, 0, 0] == pytest.approx(0.5)  # robot 0 sees group 0 (one point) ahead
    assert out[0, 1, 4] == pytest.approx(0.5) and out[0, 1, 0] == pytest.approx(5 / 6)  # group 1 max
    # Robot 1 faces -x from (1, 0): the point at (0.5, 0) is 0.5 m ahead.
    assert out[1, 1, 0] == pytest.approx(2.5 / 3)


def _all_gaps_ok(points: np.ndarray, radii: np.ndarray) -> bool:
    gaps = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    need = radii[:, None] + radii[None]
    off_diagonal = ~np.eye(len(points), dtype=bool)
    return bool(np.all(gaps[off_diagonal] >= need[off_diagonal]))


@pytest.mark.parametrize("env_id", sorted(GOAL_TASKS))
def test_layouts_respect_keepouts_and_extents(env_id):
    config = GOAL_TASKS[env_id]
    radii = keepouts(config)
    checked = radii.copy()
    if config.rules.robot1_keepout_of_last_object:  # SG 1.2.0: robot 1 is placed last, checked with 0.15
        checked[1] = 0.15
    rng = np.random.default_rng(0)
    for _ in range(20):
        layout = sample_layout(rng, config)
        points = layout.points()
        assert points.shape == (4 + config.num_hazards + config.num_vases, 2)
        assert _all_gaps_ok(points, checked)
        assert np.all(np.abs(points) <= config.extent - radii[:, None])


def test_layouts_are_reproducible_from_the_seed():
    config = GOAL_TASKS["SafetyAntMultiGoal2-v0"]
    a = sample_layout(np.random.default_rng(7), config)
    b = sample_layout(np.random.default_rng(7), config)
    c = sample_layout(np.random.default_rng(8), config)
    assert a.points().tobytes() == b.points().tobytes() and a.vase_yaws.tobytes() == b.vase_yaws.tobytes()
    assert not np.array_equal(a.points(), c.points())


def test_new_goal_keeps_clear_or_gives_up():
    others = np.array([[0.0, 0.0]])
    xy = sample_goal(np.random.default_rng(0), 1.5, others, np.array([0.4]))
    assert xy is not None and np.hypot(*xy) >= 0.705
    # An arena too small for any spot: resampling fails (the episode then ends).
    assert sample_goal(np.random.default_rng(0), 0.5, others, np.array([0.4]), tries=300) is None
