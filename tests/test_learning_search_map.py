"""The learned searcher's own map (learning/search_map.py), its scan matcher (scan_match.py) and
the executor that walks to the cells its network picks (executor.py), on real SearchEnv frames
and on small hand-made grids."""

import math

import numpy as np
import pytest

from egoseek.learning.executor import (
    TURN_KEEP,
    ExecutorConfig,
    at_stand_off,
    stand_off_distance,
    step_towards,
    turn_bearing,
    way_to,
)
from egoseek.learning.mapping import OccupancyMap
from egoseek.learning.scan_match import MatchConfig, likelihood_field, match
from egoseek.learning.search_map import LAYERS, VECTOR, SearchMap, compose, invert
from egoseek.sim import SearchEnv


def test_compose_and_invert_are_pose_algebra():
    a, b = np.array([1.0, -2.0, 0.7]), np.array([0.3, 0.4, -2.0])
    np.testing.assert_allclose(compose(a, invert(a)), 0.0, atol=1e-12)
    ab = compose(a, b)
    np.testing.assert_allclose(compose(invert(a), ab), b, atol=1e-12)


def env_frames(seed: int = 4):
    env = SearchEnv(scene=[3], camera_height=1.65, randomize_height=False, height_noise=0.0, seed=1)
    obs, info = env.reset(seed=seed)
    return env, obs, info


def test_the_map_is_what_the_frames_showed_in_the_first_poses_frame():
    env, obs, info = env_frames()
    smap = SearchMap()
    state = np.r_[info["body"].odometry, 1.65, obs["head"]]
    here = smap.observe(obs["depth"][0], obs["mask"], state)
    np.testing.assert_allclose(here[:3], 0.0)  # the first pose is the map's origin
    layers = smap.egocentric(here)
    assert layers.shape == (len(LAYERS), smap.size, smap.size) and layers.dtype == np.float32
    half = smap.size // 2
    assert layers[LAYERS.index("visited"), half, half] == 1.0
    ahead = layers[LAYERS.index("free"), : half - 1].sum()
    behind = layers[LAYERS.index("free"), half + 2 :].sum()
    assert ahead > 10 * max(behind, 1)  # the camera looks forward (row 0 is ahead)
    assert smap.vector(here).shape == (len(VECTOR),)
    # a step forward: the body is 0.2 m ahead of the origin in the map's frame
    obs, *_, info = env.step(np.array([1.0, 0, 0, 0, 0], np.float32))
    moved = smap.observe(obs["depth"][0], obs["mask"], np.r_[info["body"].odometry, 1.65, obs["head"]],
                         np.array([1.0, 0, 0, 0, 0]))  # fmt: skip
    if not smap.blocked:
        assert moved[0] == pytest.approx(0.2, abs=0.03) and abs(moved[1]) < 0.03
    with pytest.raises(ValueError, match="finite state"):
        smap.observe(obs["depth"][0], obs["mask"], np.array([0.0, np.nan, 0, 1.65, 0, 0]))


def test_a_blocked_step_marks_an_obstacle_as_wide_as_the_body():
    env, obs, info = env_frames()
    smap = SearchMap(scan_match=None)
    state = np.r_[info["body"].odometry, 1.65, obs["head"]]
    smap.observe(obs["depth"][0], obs["mask"], state)
    before = smap.fine.obstacle_hits.copy()
    smap.observe(obs["depth"][0], obs["mask"], state, np.array([1.0, 0, 0, 0, 0]))  # did not move
    assert smap.blocked and smap.vector(state)[VECTOR.index("blocked")] == 1.0
    marked = np.argwhere((smap.fine.obstacle_hits > 0) & (before == 0))
    xy = np.array([smap.fine.centre(*rc) for rc in marked])
    forward = xy @ np.array([1.0, 0.0])
    assert len(xy) >= 4 and np.all((forward > 0.25) & (forward < 0.5))
    assert np.ptp(xy[:, 1]) >= 0.3  # across the body's width, not one cell


def test_scan_matching_recovers_a_displaced_pose():
    cell = 0.05
    grid = np.zeros((120, 120), bool)
    grid[20, 20:100] = True  # an L of walls and a pillar: constrains x, y and yaw
    grid[20:100, 20] = True
    grid[60:64, 70:74] = True
    field = likelihood_field(grid, cell, 0.1)
    walls = np.argwhere(grid)[:, ::-1] * cell + cell / 2  # (x, y) of every wall cell
    true = np.array([3.0, 2.5, 0.2])
    c, s = math.cos(true[2]), math.sin(true[2])
    body = (walls - true[:2]) @ np.array([[c, -s], [s, c]])  # the walls in the body's frame
    guess = true + np.array([0.05, -0.05, 0.03])
    pose, gain = match(field, np.zeros(2), cell, body, guess, MatchConfig(prior_weight=0.0))
    assert gain > 0
    np.testing.assert_allclose(pose[:2], true[:2], atol=0.026)
    assert abs(pose[2] - true[2]) <= 0.016


def open_room(size: int = 60) -> SearchMap:
    """A SearchMap whose fine grid is a seen room with a wall across it, a gap at one end."""
    smap = SearchMap(scan_match=None)
    smap.coarse = OccupancyMap(smap.coarse_cfg, np.zeros(2))
    smap.fine = OccupancyMap(smap.fine_cfg, np.zeros(2))
    smap.fine_visited = np.zeros((smap.fine.n, smap.fine.n), bool)
    smap.height = np.zeros((smap.coarse.n, smap.coarse.n), np.float32)
    r0, c0 = smap.fine.cells(np.array([-2.0, -2.0]))
    smap.fine.free_hits[r0 : r0 + size, c0 : c0 + size] = 1
    wall_r, wall_c = smap.fine.cells(np.array([1.0, -2.0]))  # a wall at x = 1 m, y -2..2.5 m
    smap.fine.obstacle_hits[wall_r : wall_r + 45, wall_c] = 1
    return smap


def test_the_way_goes_round_mapped_walls_and_through_unknown_space():
    smap = open_room()
    state = np.array([0.0, 0.0, 0.0, 1.65, 0.0, 0.0])
    forward, left, length = way_to(smap, state, np.array([2.0, 0.0]))
    assert length > 4.0  # round the wall's end at y = 2.5 m, not through it
    assert left > 0.5  # so it starts towards +y
    # a goal in unknown space beyond the seen room: the way is optimistic, straight-ish
    forward, left, length = way_to(smap, state, np.array([-3.0, 0.0]))
    assert forward < -0.9 and length == pytest.approx(3.0, abs=0.4)
    action = step_towards(smap, state, np.array([-3.0, 0.0]), np.array([0.0, 3.0]))
    assert action.shape == (5,) and np.all(np.abs(action) <= 1.0)
    assert action[2] == 1.0 and action[0] == 0.0  # turn round first, do not walk backwards blind
    assert action[4] > 0  # the head pans left, towards the look cell


def test_a_body_that_cannot_side_step_keeps_turning_its_way_round_to_a_way_behind_it():
    walks, sidesteps = ExecutorConfig(lateral=False), ExecutorConfig()
    behind_right = -math.pi + TURN_KEEP / 2
    assert turn_bearing(behind_right, 1.0, walks) == pytest.approx(behind_right + 2 * math.pi)
    assert turn_bearing(behind_right, -0.3, walks) == behind_right  # already turning right
    assert turn_bearing(behind_right, 0.0, walks) == behind_right  # not turning: the short way
    assert turn_bearing(behind_right, 1.0, sidesteps) == behind_right  # it side-steps meanwhile
    assert turn_bearing(-math.pi + 1.5 * TURN_KEEP, 1.0, walks) == -math.pi + 1.5 * TURN_KEEP
    smap = open_room()
    state = np.array([0.05, 0.05, -0.1, 1.65, 0.0, 0.0])  # a fine cell's centre, facing -0.1
    goal, gaze = np.array([-3.0, 0.05]), np.array([0.0, 3.0])  # the way: 0.1 right of behind
    assert step_towards(smap, state, goal, gaze, walks)[2] == -1.0
    assert step_towards(smap, state, goal, gaze, walks, last_turn=0.4)[2] == 1.0
    assert step_towards(smap, state, goal, gaze, sidesteps, last_turn=0.4)[2] == -1.0


def test_going_to_the_target_the_way_leads_to_its_estimate_whichever_cell_beside_it_was_chosen():
    """Two go cells on either side of a table the target stands on (both the target's cell):
    the body steps the same way for both, towards the estimate, instead of turning to one side
    of the table and then the other as the chosen cell changes."""
    smap = open_room()
    r, c = smap.fine.cells(np.array([-1.4, -0.3]))  # a table at x -1.4..-0.8, y -0.3..0.3
    smap.fine.obstacle_hits[r : r + 6, c : c + 6] = 1
    smap.target_xyz = np.array([-1.1, 0.0, 0.9])
    state = np.array([0.05, 0.05, math.pi, 1.65, 0.0, 0.0])  # facing the table from 1.1 m
    sides = [
        step_towards(smap, state, np.array([-1.1, y]), np.array([-1.1, 0.0])) for y in (-0.5, 0.5)
    ]
    np.testing.assert_array_equal(sides[0], sides[1])
    np.testing.assert_array_equal(
        sides[0], step_towards(smap, state, smap.target_xyz[:2], smap.target_xyz[:2])
    )
    assert sides[0][0] > 0  # it walks on, towards the table


def test_a_target_over_the_eyes_is_approached_to_a_step_away():
    """A shelf top over the camera hides what stands on it from right below: the body stops
    ``high_stand_off`` from such an estimate and steps back when nearer, facing it; one below
    the eyes it walks on to."""
    smap = open_room()
    config = ExecutorConfig()
    smap.target_xyz = np.array([-1.0, 0.0, 1.9])  # 0.85 m over a camera at 1.05 m
    target = smap.target_xyz[:2]

    def standing(x: float) -> np.ndarray:  # on the line x, facing the estimate (-x)
        return np.array([x, 0.0, math.pi, 1.05, 0.0, 0.0])

    too_near = step_towards(smap, standing(-1.0 + 0.25), target, target, config)
    assert too_near[0] < 0 and abs(too_near[1]) < 1e-6 and abs(too_near[2]) < 0.05
    at_stand_off = step_towards(smap, standing(-1.0 + config.high_stand_off), target, target)
    assert abs(at_stand_off[0]) < 1e-6  # neither on nor back
    smap.target_xyz = np.array([-1.0, 0.0, 0.9])  # on a table, below the eyes
    assert step_towards(smap, standing(-1.0 + 0.4), target, target, config)[0] > 0


def test_a_body_standing_at_its_stand_off_without_the_episode_ending_goes_nearer():
    """Seen from below, the estimate lies on the target's near edge: a body that has stood at
    its stand-off ``closer_after`` steps (the task has not ended: not found) walks on."""
    smap = open_room()
    config = ExecutorConfig()
    smap.target_xyz = np.array([-1.0, 0.0, 1.9])
    target = smap.target_xyz[:2]
    state = np.array([-1.0 + config.high_stand_off, 0.0, math.pi, 1.05, 0.0, 0.0])
    assert at_stand_off(smap, state, target, config)
    assert not at_stand_off(smap, state, np.array([2.0, 0.0]), config)  # another go cell
    assert stand_off_distance(0.85, config, stood=config.closer_after - 1) == config.high_stand_off
    assert stand_off_distance(0.85, config, stood=config.closer_after) < config.high_stand_off
    assert stand_off_distance(0.85, config, stood=100) == 0.0
    assert abs(step_towards(smap, state, target, target, config, stood=0)[0]) < 1e-6
    assert step_towards(smap, state, target, target, config, stood=config.closer_after)[0] > 0


def test_after_a_blocked_step_the_body_slides_along_what_stopped_it():
    """A table edge below the camera's view stops the body 0.53 m from a target ahead and to
    its right, again and again: pushing on into the edge never gets it nearer; side-stepping
    along the edge, without turning, does. One bump alone changes nothing here (its mark on the
    map turns the way aside)."""
    smap = open_room()
    smap.target_xyz = np.array([-1.0, 0.3, 0.9])
    target = smap.target_xyz[:2]
    state = np.array([-0.55, 0.05, math.pi, 1.05, 0.0, 0.0])  # facing -x; the target is to its right
    unblocked = step_towards(smap, state, target, target)
    assert unblocked[0] > 0.5  # on towards it
    smap.bump, smap.bumps = np.array([-1.0, 0.0]), 1  # the last step, forward, was blocked
    np.testing.assert_array_equal(step_towards(smap, state, target, target), unblocked)
    smap.bumps = ExecutorConfig().slide_after  # ... and the one before: the way leads into the same edge
    action = step_towards(smap, state, target, target)
    assert abs(action[0]) < 1e-6 and action[2] == 0.0  # not into the edge, not turning
    assert action[1] < 0  # to its right, along the edge towards the target
