"""The abstract agent: action scaling, limits, the head-locked mode, collisions against real
free space built from exact geometry (sim/occupancy.FreeSpace)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from egoseek.sim.agent import AbstractAgent, AgentConfig
from egoseek.sim.occupancy import FreeSpace

WALL_X = 2.0  # the near face of a wall across the room


@pytest.fixture(scope="module")
def free_space() -> FreeSpace:
    """A 10 m x 10 m floor with a wall whose face is the plane x = 2 for |y| < 3."""
    return FreeSpace(box(-5, -5, 5, 5), [box(WALL_X, -3, WALL_X + 0.1, 3)])


def agent_at(free_space, x=0.0, y=0.0, yaw=0.0, **config) -> AbstractAgent:
    agent = AbstractAgent(free_space, AgentConfig(**config))
    agent.reset([x, y, yaw, 1.65, 0.0, 0.0])
    return agent


def test_full_action_moves_by_max_step_in_the_body_frame(free_space):
    cfg = AgentConfig()
    agent = agent_at(free_space, yaw=math.pi / 2)  # facing +Y
    state, blocked = agent.step([1, 1, 1, 1, 1])
    assert not blocked
    dx, dy, dyaw, dtilt, dpan = cfg.max_step
    # forward is +Y, left is -X
    np.testing.assert_allclose(state[:2], [-dy, dx], atol=1e-12)
    assert state[2] == pytest.approx(math.pi / 2 + dyaw)
    assert state[3] == 1.65  # the agent never changes the height
    assert state[4] == pytest.approx(dtilt) and state[5] == pytest.approx(dpan)
    assert agent.path_length == pytest.approx(math.hypot(dx, dy))


def test_actions_beyond_one_are_clipped_and_half_actions_scale(free_space):
    agent = agent_at(free_space)
    state, _ = agent.step([5.0, 0, -3.0, 0, 0])
    assert state[0] == pytest.approx(AgentConfig().max_step[0])
    assert state[2] == pytest.approx(-AgentConfig().max_step[2])
    agent = agent_at(free_space)
    state, _ = agent.step([0.5, -0.5, 0, 0, 0])
    np.testing.assert_allclose(state[:2], [0.1, -0.05])


def test_head_stops_at_its_limits(free_space):
    cfg = AgentConfig()
    agent = agent_at(free_space)
    for _ in range(20):
        state, _ = agent.step([0, 0, 0, -1, 1])
    assert state[4] == pytest.approx(cfg.tilt_limits[0])
    assert state[5] == pytest.approx(cfg.pan_limits[1])
    state, _ = agent.step([0, 0, 0, 1, -1])  # leaves the limit at once: no wind-up
    assert state[4] == pytest.approx(cfg.tilt_limits[0] + cfg.max_step[3])


def test_head_locked_mode_ignores_head_actions(free_space):
    agent = agent_at(free_space, head_enabled=False)
    for _ in range(3):
        state, _ = agent.step([0, 0, 1, 1, 1])
    assert state[4] == 0.0 and state[5] == 0.0
    assert state[2] == pytest.approx(3 * AgentConfig().max_step[2])


def test_move_into_a_wall_stops_before_it_and_counts(free_space):
    radius = AgentConfig().body_radius
    agent = agent_at(free_space, x=1.0)
    blocked_steps = 0
    for _ in range(10):
        state, blocked = agent.step([1, 0, 0, 0, 0])
        blocked_steps += blocked
        # exact geometry: the cylinder never overlaps the wall
        assert state[0] + radius < WALL_X
    assert blocked_steps >= 5 and agent.collisions == blocked_steps
    # it stopped close to the wall: within the safety margin, one grid cell and the bisection
    gap = WALL_X - (state[0] + radius)
    assert 0 < gap < 0.02 + 0.02 + 0.01
    # moving away again is not a collision
    _, blocked = agent.step([-1, 0, 0, 0, 0])
    assert not blocked and agent.collisions == blocked_steps


def test_a_move_does_not_tunnel_through_a_thin_wall(free_space):
    # a diagonal full step from just in front of the wall end never jumps over it
    agent = agent_at(free_space, x=WALL_X - 0.3, y=2.9, yaw=0.0)
    for _ in range(5):
        state, _ = agent.step([1, 0, 0, 0, 0])
        assert state[0] < WALL_X or abs(state[1]) > 3


def test_turning_in_place_never_collides(free_space):
    agent = agent_at(free_space, x=WALL_X - 0.28)
    for _ in range(20):
        _, blocked = agent.step([0, 0, 1, 0, 0])
        assert not blocked
    assert -math.pi <= agent.state[2] < math.pi


def test_lower_gain_lags_and_catches_up(free_space):
    agent = agent_at(free_space, gain=0.5)
    state, _ = agent.step([1, 0, 0, 0, 0])
    assert state[0] == pytest.approx(0.1)  # half of the 0.2 m target
    state, _ = agent.step([0, 0, 0, 0, 0])
    assert state[0] == pytest.approx(0.15)  # the rest carries over


def test_start_in_collision_and_bad_actions_are_rejected(free_space):
    agent = AbstractAgent(free_space)
    with pytest.raises(ValueError, match="does not fit"):
        agent.reset([WALL_X, 0, 0, 1.65, 0, 0])
    agent.reset([0, 0, 0, 1.65, 0, 0])
    with pytest.raises(ValueError, match="finite"):
        agent.step([np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="5 finite"):
        agent.step([0, 0, 0])
    with pytest.raises(ValueError, match="gain"):
        AgentConfig(gain=0.0)
