"""The CPU recipe's memory: the egocentric map from real renders, odometry from camera poses, a
policy that keeps it (and forks it for imagination), training with it, and serving it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from egoseek.learning.checkpoint import load_checkpoint
from egoseek.learning.mapping import OccupancyMap, shortest_path
from egoseek.learning.memory import (
    LAYERS,
    PLANNER,
    VECTOR,
    EgoMemory,
    state_from_camera_pose,
    unpack,
    vector_width,
)
from egoseek.learning.policy import LearnedPolicy, PolicyError, policy_payload
from egoseek.learning.sac_config import cpu
from egoseek.learning.sac_curl import SacCurl
from egoseek.learning.serving import PolicyServer
from egoseek.learning.train import Trainer, make_env, train
from egoseek.messages import ActRequest, BodyPose, DepthImage
from egoseek.sim.mask_features import mask_features
from egoseek.sim.render import camera_pose_from_state

FREE, OBSTACLE, VISITED, TARGET = (1 << i for i in range(len(LAYERS)))


def with_body(info: dict, **facts) -> dict:
    """SearchEnv's ``info`` with the body's facts changed (what the full-body loop sets)."""
    return {**info, "body": dataclasses.replace(info["body"], **facts)}


def small_memory_cpu(**overrides):
    base = dict(hidden_dim=16, latent_dim=8, conv_filters=4, train_homes=1, eval_episodes=1,
                log_every=20, total_steps=120, batch_size=8, demo_episodes=1,
                bc_pretrain_updates=3, dagger_rounds=1, dagger_episodes=1, eval_every=1000,
                checkpoint_every=60, memory_size=16, memory_cell=0.5, previous_action=True)  # fmt: skip
    return dataclasses.replace(cpu(), **{**base, **overrides})


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_state_from_camera_pose_inverts_the_renderer():
    rng = np.random.default_rng(0)
    for _ in range(50):
        state = np.array([*rng.uniform(-5, 5, 2), rng.uniform(-3.1, 3.1), rng.uniform(0.4, 1.8),
                          rng.uniform(-1.0, 0.6), rng.uniform(-1.4, 1.4)])  # fmt: skip
        back = state_from_camera_pose(camera_pose_from_state(state), state[4], state[5])
        np.testing.assert_allclose(back, state, atol=1e-9)
    with pytest.raises(ValueError, match="4x4"):
        state_from_camera_pose(np.eye(3), 0.0, 0.0)


def test_unpack_gives_one_channel_per_layer():
    packed = np.array([[[FREE | VISITED, OBSTACLE], [TARGET, 0]]], np.uint8)
    maps = unpack(packed)
    assert maps.shape == (1, 4, 2, 2)
    assert maps[0, :, 0, 0].tolist() == [1, 0, 1, 0] and maps[0, :, 1, 0].tolist() == [0, 0, 0, 1]


def test_the_map_shows_what_the_camera_saw_in_the_body_frame():
    env = make_env(small_memory_cpu(), seed=0, randomize_height=False, camera_height=1.65,
                   height_noise=0.0, placement="no-cabinets")  # fmt: skip
    obs, info = env.reset(seed=1)
    memory = EgoMemory(size=32, cell=0.25)
    packed = memory.observe(obs["depth"][0], obs["mask"], info["state"])
    assert packed.shape == (32, 32) and packed.dtype == np.uint8
    assert packed[16, 16] & VISITED  # the agent stands at the centre
    rows = np.nonzero(packed & (FREE | OBSTACLE))[0]
    assert rows.size > 20 and np.mean(rows < 16) > 0.9  # what it saw lies ahead (rows above)
    # turned half a circle on the spot, the same world map is seen behind (rows below)
    turned = info["state"].copy()
    turned[2] += np.pi
    rows_behind = np.nonzero(memory.egocentric(turned) & (FREE | OBSTACLE))[0]
    assert np.mean(rows_behind > 15) > 0.9
    memory.reset()
    assert memory.map is None
    with pytest.raises(ValueError, match="finite state"):
        memory.observe(obs["depth"][0], obs["mask"], np.full(6, np.nan))


def test_the_target_layer_marks_a_target_in_view():
    env = make_env(small_memory_cpu(), seed=0, randomize_height=False, camera_height=1.65,
                   height_noise=0.0, placement="no-cabinets")  # fmt: skip
    from egoseek.learning.mapping import target_visible

    for seed in range(40):  # find a start that sees the target
        obs, info = env.reset(seed=seed)
        if target_visible(obs):
            break
    else:
        pytest.skip("no start with the target in view in 40 resets")
    packed = EgoMemory(size=48, cell=0.2).observe(obs["depth"][0], obs["mask"], info["state"])
    assert (packed & TARGET).any()


def test_a_blocked_move_sets_the_flag_and_marks_an_obstacle():
    env = make_env(small_memory_cpu(), seed=0, randomize_height=False, camera_height=1.65,
                   height_noise=0.0, placement="no-cabinets")  # fmt: skip
    obs, info = env.reset(seed=0)
    memory = EgoMemory(size=32, cell=0.25)
    memory.observe(obs["depth"][0], obs["mask"], info["state"])
    forward = np.array([1.0, 0, 0, 0, 0], np.float32)
    flags = []
    for _ in range(60):  # walk straight ahead until a wall or furniture stops the body
        obs, _, _, _, info = env.step(forward)
        memory.observe(obs["depth"][0], obs["mask"], info["state"], forward)
        flags.append(memory.vector[4])
        if flags[-1]:
            break
    assert flags[-1] == 1.0 and not any(flags[:-1]) and info["collisions"] > 0
    # standing still is not blocked
    memory.observe(obs["depth"][0], obs["mask"], info["state"], np.zeros(5, np.float32))
    assert memory.vector[4] == 0.0


def walled_room() -> np.ndarray:
    """20 x 20 cells, all seen floor, a wall across row 10 with a gap at columns 2-3."""
    grid = np.full((20, 20), OccupancyMap.FREE, np.int8)
    grid[10, :] = OccupancyMap.OBSTACLE
    grid[10, 2:4] = OccupancyMap.FREE
    return grid


def test_the_path_to_a_target_goes_round_a_wall_through_its_gap():
    grid, visited = walled_room(), np.zeros((20, 20), bool)
    path = shortest_path(grid, visited, start=(5, 15), target=(15, 15), cell=0.3)
    assert tuple(path[0]) == (5, 15) and tuple(path[-1]) == (15, 15)
    assert any(tuple(c) in ((10, 2), (10, 3)) for c in path)  # through the gap
    assert all(grid[tuple(c)] != OccupancyMap.OBSTACLE for c in path)
    assert (np.abs(np.diff(path, axis=0)) <= 1).all()  # 8-connected steps
    # a target inside an obstacle: the path ends at the nearest reachable cell beside it
    grid[15, 15] = OccupancyMap.OBSTACLE
    end = shortest_path(grid, visited, (5, 15), (15, 15), 0.3)[-1]
    assert max(abs(end[0] - 15), abs(end[1] - 15)) == 1
    # walled off completely: no way through, the nearest reachable cell is on this side
    grid[10, 2:4] = OccupancyMap.OBSTACLE
    assert shortest_path(grid, visited, (5, 15), (15, 15), 0.3)[-1][0] < 10


def test_a_target_seen_over_a_wall_with_no_known_way_leads_to_the_frontier_nearest_it():
    grid, visited = walled_room(), np.zeros((20, 20), bool)
    grid[10, 2:4] = OccupancyMap.OBSTACLE  # no gap: the far side cannot be reached yet
    grid[:10, 17:] = OccupancyMap.UNKNOWN  # but this side is unexplored on the right
    path = shortest_path(grid, visited, (5, 5), (15, 5), 0.3)
    goal = tuple(path[-1])
    assert goal[1] == 16 and goal[0] >= 7  # the frontier, at its end nearest the target
    assert all(tuple(c)[0] < 10 for c in path)  # never into the wall


def test_without_a_target_the_path_leads_to_a_frontier_not_yet_visited():
    grid, visited = walled_room(), np.zeros((20, 20), bool)
    assert len(shortest_path(grid, visited, (5, 15), None, 0.3)) == 0  # all seen: nothing left
    grid[:, 17:] = OccupancyMap.UNKNOWN  # the right of the room unseen
    path = shortest_path(grid, visited, (5, 5), None, 0.3)
    goal = tuple(path[-1])
    assert grid[goal] == OccupancyMap.FREE and goal[1] == 16  # seen floor next to the unknown
    visited[max(0, goal[0] - 1) : goal[0] + 2, 15:17] = True  # stood there: go elsewhere
    other = tuple(shortest_path(grid, visited, (5, 5), None, 0.3)[-1])
    assert other != goal and other[1] == 16 and abs(other[0] - goal[0]) >= 2
    assert len(shortest_path(np.zeros((5, 5), np.int8), visited[:5, :5], (2, 2), None, 0.3)) == 0


def test_a_target_by_a_table_corner_is_approached_from_a_cell_the_body_fits_on():
    from scipy import ndimage

    grid, visited = np.full((40, 40), OccupancyMap.FREE, np.int8), np.zeros((40, 40), bool)
    grid[10:21, 10:21] = OccupancyMap.OBSTACLE  # a table; the target on its corner
    clearance = ndimage.distance_transform_edt(grid != OccupancyMap.OBSTACLE) * 0.1
    goal = tuple(shortest_path(grid, visited, (35, 35), (20, 20), cell=0.1)[-1])
    assert clearance[goal] >= 0.3 - 1e-9  # body radius 0.25 + half the 0.1 margin
    assert np.hypot(goal[0] - 20, goal[1] - 20) * 0.1 <= 0.45
    # a passable cell (clearance over 0.8 radius) nearer the target was there to be chosen
    passable = np.argwhere(clearance > 0.2)
    assert (np.hypot(*(passable - 20).T) < np.hypot(goal[0] - 20, goal[1] - 20)).any()
    # fetch's wider base (0.28 m) is brought to a cell it fits on, further out than that one
    wide = tuple(shortest_path(grid, visited, (35, 35), (20, 20), cell=0.1, body_radius=0.28)[-1])
    assert clearance[wide] >= 0.33 - 1e-9 > clearance[goal]


def test_the_path_hint_keeps_the_clearance_of_the_body_the_policy_drives(tmp_path):
    """``BodySense.body_radius`` (a body wider than the abstract agent) reaches the memory's path
    hint, survives reset and fork; a radius that is not one is refused by name."""
    policy = memory_policy(tmp_path)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=2)
    policy.reset(info)
    policy.act(obs, info=info)
    assert policy.memory.body_radius == 0.25  # the abstract agent's
    policy.act(obs, info=with_body(info, body_radius=0.28))
    assert policy.memory.body_radius == 0.28
    policy.reset(info)
    assert policy.fork().memory.body_radius == 0.28
    for bad in (-0.1, 0.0, float("nan"), "wide"):
        with pytest.raises(ValueError, match="body_radius"):
            policy.act(obs, info=with_body(info, body_radius=bad))
    # one first frame (scenario 4 has furniture near the start), the hint planned for each body
    obs, info = env.reset(seed=4)
    hints = {}
    for radius in (0.25, 0.28):
        memory = EgoMemory(policy.config.memory_size, policy.config.memory_cell, planner=True,
                           body_radius=radius)  # fmt: skip
        memory.observe(obs["depth"][0], obs["mask"], info["state"])
        hints[radius] = memory.vector[-len(PLANNER) :].copy()
    assert hints[0.25][3] == hints[0.28][3] == 1.0 and hints[0.25][2] != hints[0.28][2]


def test_an_exploration_goal_is_kept_until_another_frontier_is_a_metre_better():
    grid, visited = np.full((20, 20), OccupancyMap.FREE, np.int8), np.zeros((20, 20), bool)
    grid[:, :3] = OccupancyMap.UNKNOWN  # unseen on both sides, alike
    grid[:, 17:] = OccupancyMap.UNKNOWN
    left = tuple(shortest_path(grid, visited, (10, 9), None, 0.3)[-1])
    assert left[1] == 3  # nearer the left
    # two columns to the right the right frontier is 0.9 m nearer: the goal stays
    assert shortest_path(grid, visited, (10, 11), None, 0.3)[-1][1] == 16
    assert tuple(shortest_path(grid, visited, (10, 11), None, 0.3, previous=left)[-1]) == left
    # three columns: 1.5 m better, so it switches
    assert shortest_path(grid, visited, (10, 12), None, 0.3, previous=left)[-1][1] == 16


def test_sightings_too_near_are_ignored_and_far_ones_kept_as_a_guess():
    from egoseek.learning.mapping import BEYOND_DEPTH_GUESS

    blob = np.zeros((84, 84), bool)
    blob[40:44, 40:44] = True  # the target at the image centre
    mask, state = mask_features(blob), np.array([0.0, 0.0, 0.0, 1.65, 0.0, 0.0])
    memory = EgoMemory(size=16, cell=0.3, planner=True)

    def seen_at(metres: float) -> np.ndarray | None:
        memory.observe(np.full((84, 84), min(metres / 5.0, 1.0), np.float32), mask, state)
        return None if memory.target_xyz is None else memory.target_xyz.copy()

    guess = seen_at(9.0)  # beyond the depth's 5 m: along the ray, flagged as a guess
    assert memory.target_guessed and guess[0] == pytest.approx(BEYOND_DEPTH_GUESS, abs=0.01)
    assert abs(guess[1]) < 0.1 and memory.vector[0] == 1.0  # straight ahead, "known"
    located = seen_at(2.0)  # in range: measured, replaces the guess
    assert not memory.target_guessed and located[0] == pytest.approx(2.0, abs=0.01)
    assert seen_at(0.3)[0] == pytest.approx(2.0, abs=0.01)  # 0.3 m would have ended the task
    assert seen_at(9.0)[0] == pytest.approx(2.0, abs=0.01)  # a guess never overrides a measure


def test_the_planner_entries_point_along_the_path_in_the_body_frame():
    env = make_env(small_memory_cpu(), seed=0, randomize_height=False, camera_height=1.65,
                   height_noise=0.0, placement="no-cabinets")  # fmt: skip
    obs, info = env.reset(seed=1)
    plain, planned = EgoMemory(size=32, cell=0.3), EgoMemory(size=32, cell=0.3, planner=True)
    plain.observe(obs["depth"][0], obs["mask"], info["state"])
    planned.observe(obs["depth"][0], obs["mask"], info["state"])
    assert plain.vector.shape == (len(VECTOR),) and planned.width == len(VECTOR) + len(PLANNER)
    np.testing.assert_array_equal(planned.vector[: len(VECTOR)], plain.vector)
    forward, left, length, found = planned.vector[len(VECTOR) :]
    # the first frame shows floor ahead and unknown beyond it: a frontier ahead, in view
    assert found == 1.0 and 0 < length <= 1 and forward > 0.3
    assert np.hypot(forward, left) == pytest.approx(1.0, abs=1e-5)
    # the same world path seen from a body turned by 90 degrees to the left: it lies to the right
    turned = info["state"].copy()
    turned[2] += np.pi / 2
    hint = planned._path_hint(turned)
    assert hint[1] == pytest.approx(-forward, abs=0.35) and hint[3] == 1.0
    assert vector_width(small_memory_cpu()) == planned.width
    assert vector_width(small_memory_cpu(memory_planner=False)) == len(VECTOR)
    assert vector_width(small_memory_cpu(memory_size=0)) == 0


def test_the_body_footprint_clears_obstacles_mapped_where_it_stands():
    memory = EgoMemory(size=16, cell=0.3, planner=True)
    env = make_env(small_memory_cpu(), seed=0, randomize_height=False, camera_height=1.65,
                   height_noise=0.0, placement="no-cabinets")  # fmt: skip
    obs, info = env.reset(seed=1)
    memory.observe(obs["depth"][0], obs["mask"], info["state"])
    for grid_map in (memory.map, memory.plan_map):  # a stray mark under the body
        grid_map.obstacle_hits[grid_map.cells(info["state"][:2])] += 1
    memory.observe(obs["depth"][0], obs["mask"], info["state"])
    for grid_map in (memory.map, memory.plan_map):
        assert grid_map.obstacle_hits[grid_map.cells(info["state"][:2])] == 0
    assert memory.vector[-1] == 1.0  # and a path off the spot exists


def test_the_planner_teacher_finds_the_target_from_the_students_memory():
    from egoseek.learning.baselines import RandomPolicy
    from egoseek.learning.evaluate import evaluate
    from egoseek.learning.teachers import make_teacher

    teacher = make_teacher("planner")
    assert teacher.memory.size == 64 and teacher.memory.planner
    assert make_teacher("planner", small_memory_cpu()).memory.size == 16
    result = evaluate(teacher, episodes=6, camera_height=1.65, placement="no-cabinets", homes=3,
                      progress=False)  # fmt: skip
    # the recipe's teacher: 95% on 100 episodes (docs/learning.md); random finds nothing here
    assert result["success_rate"] >= 4 / 6 and result["collisions_per_episode"] < 5
    chance = evaluate(RandomPolicy(0), episodes=6, camera_height=1.65, placement="no-cabinets",
                      homes=3, progress=False)  # fmt: skip
    assert chance["success_rate"] < result["success_rate"] - 0.5
    with pytest.raises(ValueError, match="odometry"):
        teacher.act({"depth": np.zeros((5, 84, 84)), "mask": np.zeros(29)}, info={})


def test_the_forward_planner_teacher_never_side_steps():
    from egoseek.learning.teachers import make_teacher

    teacher = make_teacher("planner-forward")
    env = make_env(small_memory_cpu(), seed=0, randomize_height=False, camera_height=1.05,
                   height_noise=0.0, placement="no-cabinets")  # fmt: skip
    obs, info = env.reset(seed=3)
    teacher.reset(info)
    actions = []
    for _ in range(30):
        actions.append(teacher.act(obs, info=info))
        obs, _, terminated, truncated, info = env.step(actions[-1])
        if terminated or truncated:
            break
    actions = np.array(actions)
    assert (actions[:, 1] == 0).all() and np.abs(actions[:, [0, 2]]).sum() > 1  # it does move


def test_the_planner_teacher_reads_the_full_body_loops_info_as_the_student_does():
    """In the loop (fetch drops side-steps) the teacher too takes its last move from odometry,
    so no phantom blocks; ``blocked`` keeps the asked move; ``body_radius`` reaches its hint."""
    from egoseek.learning.teachers import make_teacher

    teacher = make_teacher("planner")
    env = make_env(small_memory_cpu(), seed=0)
    obs, info = env.reset(seed=2)
    for loop, bumper, blocked in ((False, False, 1.0), (True, False, 0.0), (True, True, 1.0)):
        teacher.reset(info)
        teacher.act(obs, info=with_body(info, action_from_odometry=loop))
        teacher.last_action = np.array([1.0, 1.0, 0, 0, 0], np.float32)  # asked; it stayed put
        teacher.act(obs, info=with_body(info, action_from_odometry=loop, blocked=bumper,
                                        body_radius=0.28))  # fmt: skip
        assert teacher.memory.vector[4] == blocked and teacher.memory.body_radius == 0.28


def memory_policy(tmp_path) -> LearnedPolicy:
    payload = policy_payload(SacCurl(small_memory_cpu(), seed=0), recipe="cpu", steps=0, seed=0,
                             head_enabled=True, wall_s=0.0)  # fmt: skip
    torch.save(payload, tmp_path / "policy.pt")
    return LearnedPolicy.load(tmp_path / "policy.pt")


def test_a_memory_policy_needs_odometry_and_its_fork_leaves_it_alone(tmp_path):
    policy = memory_policy(tmp_path)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=2)
    policy.reset(info)
    assert policy.needs_state
    with pytest.raises(PolicyError, match="needs odometry"):
        policy.act(obs)
    policy.act(obs, info=info)
    start = info["state"].copy()
    before = policy.memory.egocentric(start).copy()
    twin = policy.fork()
    for _ in range(4):
        obs, _, _, _, info = env.step(np.array([1.0, 0, 1.0, 0, 1.0], np.float32))
        twin.act(obs, info=info)
    np.testing.assert_array_equal(policy.memory.egocentric(start), before)
    assert not np.array_equal(twin.memory.egocentric(start), before)  # the twin saw more
    assert twin.actor is policy.actor  # the fork shares the weights


def test_executed_action_inverts_a_move_in_the_body_frame():
    from egoseek.learning.body import executed_action

    facing_y = np.array([1.0, 2.0, np.pi / 2, 1.6, 0.0, 0.0])
    moved = np.array([0.95, 2.2, np.pi / 2 + 0.25, 1.6, 0.1, -0.2])  # 0.2 ahead, 0.05 to the left
    np.testing.assert_allclose(executed_action(facing_y, moved), [1.0, 0.5, 0.5, 0.4, -0.8],
                               atol=1e-6)  # fmt: skip
    far_right = executed_action(facing_y, facing_y + [5, 0, 0, 0, 0, 0])  # +x is its right
    np.testing.assert_allclose(far_right[:2], [0.0, -1.0], atol=1e-6)  # clipped


def test_a_body_that_is_not_the_abstract_agent_reports_no_phantom_blocks(tmp_path):
    """Fetch drops a side-step the policy asked for: with ``action_from_odometry`` the memory
    compares odometry with what the body did, so no blocked move and no obstacle are invented."""
    policy = memory_policy(tmp_path)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=2)
    for from_odometry, blocked in ((False, 1.0), (True, 0.0)):
        policy.reset(info)
        policy.act(obs, info=with_body(info, action_from_odometry=from_odometry))
        policy.last_action = np.array([0.0, 1.0, 0, 0, 0], np.float32)  # asked: a side-step
        policy.act(obs, info=with_body(info, action_from_odometry=from_odometry))
        assert policy.memory.vector[4] == blocked  # the body stayed where it was


def test_the_replanners_bumper_makes_the_memory_mark_the_block(tmp_path):
    """``info["blocked"]`` (the replanner saw the body stuck) keeps the asked move, so the same
    still body that odometry alone reports unblocked is now blocked, with an obstacle ahead."""
    policy = memory_policy(tmp_path)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=2)
    marks = {}
    for bumper in (False, True):
        policy.reset(info)
        policy.act(obs, info=with_body(info, action_from_odometry=True))
        policy.last_action = np.array([1.0, 0.0, 0, 0, 0], np.float32)  # asked: a full step ahead
        policy.act(obs, info=with_body(info, action_from_odometry=True, blocked=bumper))
        assert policy.memory.vector[4] == float(bumper)
        marks[bumper] = int(policy.memory.map.obstacle_hits.sum())
    assert marks[True] > marks[False]


def test_a_memory_policy_repeats_itself_after_reset(tmp_path):
    policy = memory_policy(tmp_path)
    env = make_env(policy.config, seed=0)

    def episode() -> np.ndarray:
        obs, info = env.reset(seed=8)
        policy.reset(info)
        actions = []
        for _ in range(6):
            actions.append(policy.act(obs, deterministic=True, info=info))
            obs, _, _, _, info = env.step(actions[-1])
        return np.array(actions)

    np.testing.assert_array_equal(episode(), episode())


def test_a_run_interrupted_between_dagger_rounds_resumes_to_the_same_policy(tmp_path):
    cfg = small_memory_cpu(dagger_rounds=2, total_steps=0, max_steps=30)
    whole = Trainer(cfg, tmp_path / "whole", recipe="cpu", progress_bar=False)
    whole.run()
    first = Trainer(cfg, tmp_path / "split", recipe="cpu", progress_bar=False)
    first.run(stop_after_phase=2)  # "killed" after the first DAgger round's checkpoint
    assert first.progress.imitation_phases == 2 and not first.progress.demos_done
    resumed = train(cfg, tmp_path / "split", recipe="cpu", resume=True, progress_bar=False)
    assert resumed.demos_done and resumed.imitation_phases == 3 and resumed.wall_s > 0
    a = load_checkpoint(tmp_path / "whole" / "policy.pt")
    b = load_checkpoint(tmp_path / "split" / "policy.pt")
    for key, value in a["actor"].items():
        assert torch.equal(value, b["actor"][key]), key
    assert (tmp_path / "split" / "metrics.jsonl").read_text().count("\n") == 1  # step 0's line


def test_replay_maps_equal_what_the_policy_builds(tmp_path):
    from egoseek.learning.actor_learner import teach_episode
    from egoseek.learning.teachers import make_teacher

    policy = memory_policy(tmp_path)
    cfg = policy.config
    trainer = Trainer(cfg, tmp_path / "run", recipe="cpu", progress_bar=False)
    env = make_env(cfg, seed=0)
    # the student drives (beta 0)
    record = teach_episode(env, make_teacher("frontier-simple"), policy, 0.0, seed=5,
                           rng=np.random.default_rng(0), cfg=cfg)  # fmt: skip
    record.into(trainer.demos)
    n = trainer.demos.written
    # the same episode again, the stored actions replayed: a fresh memory builds the same maps
    obs, info = env.reset(seed=5)
    memory = EgoMemory.for_config(cfg)
    for i in range(n):
        last = trainer.demos.action[i - 1] if i else None
        packed = memory.observe(obs["depth"][0], obs["mask"], info["body"].state(obs["head"]), last)
        np.testing.assert_array_equal(packed, trainer.demos.memory[i])
        np.testing.assert_array_equal(memory.vector, trainer.demos.memory_vector[i])
        if i + 1 < n:
            obs, _, _, _, info = env.step(trainer.demos.action[i])
    batch = trainer.demos.sample(np.random.default_rng(0), 16)
    at = trainer.demos.ep_step[:n]
    assert np.all(batch.prev_action[np.isin(batch.prev_action, 0).all(1)] == 0)
    assert (at > 0).sum() == n - 1


def test_policy_server_keeps_one_memory_per_episode_and_imagines_on_a_copy(tmp_path):
    policy = memory_policy(tmp_path)
    server = PolicyServer(policy)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=4)

    def request(obs, info, episode=1, imagine=""):
        return ActRequest(depth=obs["depth"], mask_features=obs["mask"], tilt=float(obs["head"][0]),
                          pan=float(obs["head"][1]), state=info["state"], episode=episode,
                          imagine=imagine)  # fmt: skip

    with pytest.raises(ValueError, match="needs odometry"):
        server.act_request(ActRequest(depth=obs["depth"], mask_features=obs["mask"]))
    with pytest.raises(ValueError, match="imagine"):
        server.act_request(request(obs, info, imagine="maybe"))
    server.act_request(request(obs, info))
    real = policy.memory.egocentric(info["state"]).copy()
    moved = obs
    for step in range(3):
        moved, _, _, _, moved_info = env.step(np.array([1.0, 0, 1.0, 0, 1.0], np.float32))
        server.act_request(request(moved, moved_info, imagine="start" if step == 0 else "continue"))
    np.testing.assert_array_equal(policy.memory.egocentric(info["state"]), real)
    server.act_request(request(obs, info, episode=2))  # a new episode: a new memory
    assert policy.memory.visited.sum() == 1
    # the replanner's bumper through the service: standing still after asking a step ahead
    policy.last_action = np.array([1.0, 0, 0, 0, 0], np.float32)
    server.act_request(dataclasses.replace(request(obs, info, episode=2), blocked=True))
    assert policy.memory.vector[4] == 1.0
    # the replanner names the body it drives (fetch's base): the path hint plans for it
    server.act_request(dataclasses.replace(request(obs, info, episode=2), body_radius=0.28))
    assert policy.memory.body_radius == 0.28
    with pytest.raises(ValueError, match="body_radius"):
        server.act_request(dataclasses.replace(request(obs, info, episode=2), body_radius=-1.0))


def test_streaming_odometry_comes_from_body_pose_never_the_camera_pose(tmp_path):
    policy = memory_policy(tmp_path)
    server = PolicyServer(policy, camera_height=1.2)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=6)
    state = info["state"]
    depth = obs["depth"][0]
    mask = np.zeros(depth.shape, np.uint8)
    wrong = camera_pose_from_state(state + np.array([3.0, -2.0, 1.0, 0.0, 0.0, 0.0]))
    msg = DepthImage(stamp=0.0, depth=depth, mask=mask, camera_pose=wrong,
                     tilt=float(state[4]), pan=float(state[5]), episode=3)  # fmt: skip
    # no body/pose yet (a fixed rig): the body has not moved, at the configured height
    np.testing.assert_array_equal(server.odometry(msg), [0, 0, 0, 1.2, state[4], state[5]])
    server.on_body(BodyPose(0.0, *state[:4], episode=3))
    server.on_depth(msg)  # the frame's camera pose is wrong on purpose: it must not be read
    expected = EgoMemory.for_config(policy.config)
    expected = expected.observe(depth, mask_features(mask), state)
    np.testing.assert_array_equal(policy.memory.egocentric(state), expected)
    server.on_body(BodyPose(0.0, 1.0, 2.0, 0.5, 1.6, episode=2))  # another episode's: not used
    np.testing.assert_array_equal(server.odometry(msg)[:4], [0, 0, 0, 1.2])
    with pytest.raises(ValueError, match="BodyPose must be finite"):
        server.on_body(BodyPose(0.0, float("nan"), 0.0, 0.0))


def test_a_streamed_frame_that_arrives_before_its_pose_waits_for_it(tmp_path):
    policy = memory_policy(tmp_path)
    env = make_env(policy.config, seed=0)
    obs, info = env.reset(seed=6)
    state = info["state"]
    depth = obs["depth"][0]
    mask = np.zeros(depth.shape, np.uint8)
    frame = DepthImage(stamp=0.0, depth=depth, mask=mask, tilt=float(state[4]),
                       pan=float(state[5]), episode=3, step=2)  # fmt: skip
    before = BodyPose(0.0, state[0] - 0.2, state[1], state[2], state[3], episode=3, step=1)
    its_pose = BodyPose(0.0, *state[:4], episode=3, step=2)
    in_order = PolicyServer(policy.fork())
    in_order.on_body(before)
    assert in_order.on_body(its_pose) == []
    [expected] = in_order.on_depth(frame)
    late_pose = PolicyServer(policy.fork())
    late_pose.on_body(before)
    assert late_pose.on_depth(frame) == []  # its pose is on its way: wait
    [action] = late_pose.on_body(its_pose)
    np.testing.assert_array_equal(action.values, expected.values)
    assert action.step == 2
    # a frame whose pose never comes is acted on when the next frame arrives
    assert late_pose.on_depth(dataclasses.replace(frame, step=3)) == []
    assert len(late_pose.on_depth(dataclasses.replace(frame, step=4))) == 1


def test_bench_train_reports_both_recipes_in_one_run():
    import json
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "egoseek", "bench", "train", "--json", "--updates", "1",
         "--env-steps", "20", "--threads", "1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    for key in ("paper_update_s", "cpu_update_s", "cpu_sac_update_s", "env_steps_per_s"):
        assert result[key] > 0, key
