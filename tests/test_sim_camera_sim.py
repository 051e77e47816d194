"""The camera node's library: episode book-keeping from body poses and measured head angles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_sim_task import ON_FLOOR, W, cube, room  # noqa: F401  (room is a fixture)

from egoseek.sim.camera_sim import CameraSim


@pytest.fixture
def sim(room) -> CameraSim:  # noqa: F811
    cam = CameraSim(scene=room, target=cube(), max_steps=5)
    cam.reset(options={"target": ON_FLOOR, "start": [1.0, 1.0, 0.0]})
    return cam


def test_success_when_close_and_seen(sim):
    sim.set_head(tilt=-0.6, pan=0.0)
    sim.set_body(2.45, 2.0, 0.0, 1.05)  # close, but facing away
    assert not sim.render().mask.any() and sim.status()["state"] == "running"
    sim.set_body(2.45, 2.0, math.pi, 1.05)  # facing it
    frame = sim.render()
    assert frame.mask.any()
    status = sim.status()
    assert status["state"] == "success" and status["success"]
    assert status["distance_to_target"] == pytest.approx(0.45)
    assert status["step"] == 2


def test_collisions_path_length_and_timeout(sim):
    sim.set_body(1.5, 1.0, 0.0, 1.65)
    sim.set_body(W - 0.1, 1.0, 0.0, 1.65, step=3)  # overlapping the wall: a collision
    status = sim.status()
    assert status["collisions"] == 1 and status["step"] == 3
    assert status["path_length"] == pytest.approx(0.5 + (W - 0.1 - 1.5))
    sim.set_body(1.5, 1.0, 0.0, 1.65)
    sim.set_body(1.6, 1.0, 0.0, 1.65)
    assert sim.status()["state"] == "timeout" and sim.done
    sim.set_body(1.7, 1.0, 0.0, 1.65)  # after the end: still rendered, no longer counted
    assert sim.status()["step"] == 5 and sim.body[0] == 1.7


def test_reset_starts_a_new_episode_and_bad_values_are_refused(sim):
    sim.set_body(1.5, 1.0, 0.0, 1.65)
    episode = sim.episode
    start = sim.reset()  # a target drawn on the table, a random start
    assert sim.episode == episode + 1 and sim.steps == 0 and sim.collisions == 0
    assert sim.env.target[2] == pytest.approx(0.75)
    np.testing.assert_array_equal(sim.body, start)
    with pytest.raises(ValueError, match="finite"):
        sim.set_body(math.nan, 0, 0, 1.0)
    with pytest.raises(ValueError, match="outside"):
        sim.set_body(1.0, 1.0, 0.0, 7.0)
    with pytest.raises(ValueError, match="finite"):
        sim.set_head(0.0, math.inf)
    with pytest.raises(ValueError, match="6 finite"):
        sim.render_state([0, 0, 0])


def test_the_first_start_claims_the_seeded_episode():
    from egoseek.sim.task import SearchEnv

    sim = CameraSim(scene=3, seed=5)
    first = sim.start_episode()
    assert sim.episode == 1
    _, info = SearchEnv(scene=3, camera_height=1.65).reset(seed=5)
    np.testing.assert_allclose(first[:3], info["state"][:3])  # x, y, yaw (its height is noisy)
    np.testing.assert_allclose(sim.env.target, info["target"])
    second = sim.start_episode()  # claimed already: a new episode
    assert sim.episode == 2 and not np.array_equal(second, first)


def test_poses_of_an_ended_episode_are_ignored(sim):
    old = sim.episode
    sim.reset()
    before = sim.body.copy()
    assert not sim.set_body(1.5, 1.0, 0.0, 1.65, step=4, episode=old)  # the last plan's tail
    assert sim.steps == 0 and sim.path_length == 0.0
    np.testing.assert_array_equal(sim.body, before)
    assert sim.set_body(1.5, 1.0, 0.0, 1.65, episode=sim.episode)
    assert sim.set_body(1.6, 1.0, 0.0, 1.65)  # episode 0: a publisher that does not number them
    assert sim.steps == 2
