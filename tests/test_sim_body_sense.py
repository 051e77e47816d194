"""The body's odometry: dead reckoning of the executed motion from the episode's start, its noise
model, and what SearchEnv hands a searcher (``info["body"]``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from egoseek.sim.body_sense import BodySense, Odometry, OdometryNoise, relative_pose
from egoseek.sim.task import SearchEnv


def test_noise_free_odometry_is_the_true_pose_in_the_start_frame():
    rng = np.random.default_rng(1)
    start = np.array([2.0, -1.0, 0.7])
    odometry = Odometry()
    assert np.array_equal(odometry.reset(start), np.zeros(3))
    pose = start.copy()
    for _ in range(30):
        forward, left, turn = rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1), rng.uniform(-0.5, 0.5)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pose = np.array([pose[0] + c * forward - s * left, pose[1] + s * forward + c * left,
                         pose[2] + turn])  # fmt: skip
        np.testing.assert_allclose(odometry.update(pose), relative_pose(start, pose), atol=1e-9)


def test_noise_accumulates_only_while_the_body_moves():
    odometry = Odometry(OdometryNoise(0.02, 0.02), np.random.default_rng(0))
    odometry.reset(np.zeros(3))
    moved = odometry.update(np.array([0.2, 0.0, 0.0]))
    assert not np.allclose(moved, [0.2, 0.0, 0.0], atol=1e-4)  # one noisy step
    for _ in range(5):
        assert np.array_equal(odometry.update(np.array([0.2, 0.0, 0.0])), moved)  # standing still


def test_the_noise_spreads_as_its_model_says():
    """Forward steps of 0.2 m: after n of them the lateral error's spread grows with the heading
    error (a random walk of 0.02 rad a step), the forward one as sqrt(n) * 0.02 m."""
    n, runs = 50, 400
    ends = []
    for seed in range(runs):
        odometry = Odometry(OdometryNoise(0.02, 0.02), np.random.default_rng(seed))
        odometry.reset(np.zeros(3))
        for k in range(1, n + 1):
            pose = odometry.update(np.array([0.2 * k, 0.0, 0.0]))
        ends.append(pose)
    ends = np.array(ends)
    assert abs(ends[:, 0].mean() - 0.2 * n) < 0.1  # a drifting heading shortens it a little
    assert 0.8 < ends[:, 0].std() / (0.02 * math.sqrt(n)) < 1.8
    assert 0.8 < ends[:, 2].std() / (0.02 * math.sqrt(n)) < 1.2
    assert ends[:, 1].std() > 0.5  # the heading's drift swings the path sideways by metres


def test_search_env_gives_odometry_from_the_start_and_the_same_scenarios_with_noise():
    clean = SearchEnv(scene=3, randomize_height=False, camera_height=1.2, height_noise=0.05)
    noisy = SearchEnv(scene=3, randomize_height=False, camera_height=1.2, height_noise=0.05,
                      odometry_noise=(0.02, 0.02))  # fmt: skip
    (obs_a, a), (obs_b, b) = clean.reset(seed=7), noisy.reset(seed=7)
    assert np.array_equal(a["body"].odometry, np.zeros(3)) and a["body"].camera_height == 1.2
    np.testing.assert_array_equal(obs_a["depth"], obs_b["depth"])
    action = np.array([1.0, 0.3, 0.4, 0.0, 0.2], np.float32)
    for _ in range(10):
        obs_a, *_, a = clean.step(action)
        obs_b, *_, b = noisy.step(action)
    np.testing.assert_array_equal(a["state"], b["state"])  # the same world, the same motion
    np.testing.assert_array_equal(obs_a["depth"], obs_b["depth"])
    origin = clean.reset(seed=7)[1]["state"]
    for _ in range(10):
        *_, a = clean.step(action)
    np.testing.assert_allclose(a["body"].odometry, relative_pose(origin[:3], a["state"][:3]),
                               atol=1e-9)  # fmt: skip
    assert not np.allclose(b["body"].odometry, a["body"].odometry, atol=1e-3)
    assert a["body"].camera_height == 1.2  # nominal: the per-step bobbing is not sensed
    noisy.reset(seed=7)
    for _ in range(10):
        *_, again = noisy.step(action)
    np.testing.assert_array_equal(again["body"].odometry, b["body"].odometry)  # seeded


def test_bad_noise_and_bad_body_facts_are_refused_by_name():
    for text in ("0.02", "a,b", "0.02,0.02,1", "-1,0", "nan,0"):
        with pytest.raises(ValueError, match="odometry noise"):
            OdometryNoise.parse(text)
    with pytest.raises(ValueError, match="odometry"):
        BodySense(odometry=[0.0, 0.0], camera_height=1.0)
    with pytest.raises(ValueError, match="camera_height"):
        BodySense(odometry=[0.0, 0.0, 0.0], camera_height=-1.0)
    with pytest.raises(ValueError, match="body_radius"):
        BodySense(odometry=[0.0, 0.0, 0.0], camera_height=1.0, body_radius=5.0)
    body = BodySense.of_state(np.array([1.0, 2.0, 0.5, 1.65, -0.3, 0.2]))
    np.testing.assert_array_equal(body.state([-0.3, 0.2]), [1.0, 2.0, 0.5, 1.65, -0.3, 0.2])
