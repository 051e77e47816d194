"""The learned searcher (learning/goal_policy.py, goal_train.py): what it sees, its labels, its
recipe end to end (train, resume, load, evaluate) and its bad-input errors."""

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from egoseek.learning.ablation import zero_inputs
from egoseek.learning.evaluate import evaluate
from egoseek.learning.goal_policy import (
    INPUTS,
    GoalMapPolicy,
    GoalNetConfig,
    build_net,
    cell_centres,
    cell_index,
    cell_point,
)
from egoseek.learning.goal_run import start_from_policy, train_search
from egoseek.learning.goal_train import (
    SMOKE,
    SearchRecipe,
    policy_payload,
    teacher_cells,
)
from egoseek.learning.policy import PolicyError, load_policy
from egoseek.sim import SearchEnv
from egoseek.sim.body_sense import BodySense


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # bit-for-bit comparisons and a fair share of the CI machine
    yield
    torch.set_num_threads(threads)


def untrained(seed: int = 0) -> GoalMapPolicy:
    torch.manual_seed(seed)
    recipe = SearchRecipe()
    return GoalMapPolicy(policy_payload(build_net(recipe.net), recipe, rounds=0, seed=seed,
                                        wall_s=0.0))  # fmt: skip


def test_acting_keeps_the_last_go_cell_until_another_scores_go_keep_logits_more():
    policy = untrained()
    cfg = policy.config
    near, far = cell_index(cfg, 1.2, 0.0), cell_index(cfg, 0.0, 3.0)  # ahead, and to the left
    here = np.array([0.0, 0.0, 0.0, 1.65, 0.0, 0.0])
    policy.goal_logits = np.zeros(cfg.out_size**2)
    assert policy.keep_goal(here, near) == near  # nothing kept yet: the network's choice
    turned = np.array([0.0, 0.0, math.pi / 2, 1.65, 0.0, 0.0])  # the body turned left
    kept = cell_index(cfg, *policy.smap.body_frame(turned, cell_point(cfg, here, near)))
    assert kept != near  # the same map point, now to the body's right
    policy.goal_logits[far] = cfg.go_keep - 0.5
    assert policy.keep_goal(turned, far) == kept  # better, but not by go_keep: kept
    policy.goal_logits[far] = cfg.go_keep + 0.5
    assert policy.keep_goal(turned, far) == far  # better by more: the new choice, kept from now
    assert policy.keep_goal(turned, near) == far
    policy.config = dataclasses.replace(cfg, go_keep=0.0)
    assert policy.keep_goal(turned, near) == near  # go_keep 0: the argmax every step


def test_a_body_that_cannot_step_sideways_is_never_asked_to():
    from egoseek.motion.replanner import policy_callable
    from egoseek.sim.agent import AgentConfig

    def lateral_moves(agent_config, replanner_sidesteps=None) -> tuple[int, bool]:
        env = SearchEnv(scene=[1000], image_size=84, history=5, seed=0, max_steps=40,
                        agent_config=agent_config)  # fmt: skip
        policy = untrained()
        obs, info = env.reset(seed=1000)
        policy.reset(info)
        adapter = policy_callable(policy, sidesteps=bool(replanner_sidesteps))  # a character's
        moves, done = 0, False
        while not done:
            if replanner_sidesteps is None:
                action = policy.act(obs, info=info)
            else:
                action = adapter(obs, np.r_[info["body"].odometry, info["height"], obs["head"]])
            moves += abs(float(action[1])) > 1e-6
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        env.close()
        return moves, info["body"].sidesteps

    moves, sidesteps = lateral_moves(None)
    assert sidesteps and moves > 0  # the default body side-steps: the executor uses it
    assert lateral_moves(AgentConfig(max_step=(0.2, 0.0, 0.5, 0.25, 0.25))) == (0, False)
    assert lateral_moves(None, replanner_sidesteps=False)[0] == 0  # fetch's plans: told so


def test_a_body_that_cannot_step_sideways_turns_through_to_a_go_cell_behind_it():
    """fetch's collapse (abstract:sidesteps): a go cell behind the body that the network trades
    for another as the body turns on the spot (its window turns with it), and a way near straight
    behind whose bearing's sign is a toss-up, turned the body back and forth without a step."""
    from test_learning_search_map import open_room

    from egoseek.sim.agent import wrap_angle

    policy = untrained()
    cfg = policy.config
    policy.smap = open_room()  # a seen room, the body at its origin facing +x
    left, right = np.array([-2.0, 1.2]), np.array([-1.6, -1.8])  # behind it, left and right
    state = np.array([0.0, 0.0, 0.0, 1.65, 0.0, 0.0])

    def observe(obs, info):
        policy.sidesteps = False  # fetch's BodySense
        return state.copy(), {}

    def choose(inputs, deterministic=True):
        # the network's whim: having turned a little left, it prefers the right cell, by more
        # than go_keep; at any other heading the left one
        goal_xy = right if 0.25 < state[2] < 1.0 else left
        cell = cell_index(cfg, *policy.smap.body_frame(state, goal_xy))
        policy.goal_logits = np.zeros(cfg.out_size**2)
        policy.goal_logits[cell] = cfg.go_keep + 1.0
        return cell, cell

    policy.observe, policy.choose = observe, choose
    turns = []
    for _ in range(30):
        action = policy.act({}, info=None)
        assert action[1] == 0.0  # never a side-step
        turns.append(float(action[2]))
        yaw = state[2]  # the abstract agent without side-steps (max_step 0.2 m, 0.5 rad)
        state[:2] += 0.2 * float(action[0]) * np.array([math.cos(yaw), math.sin(yaw)])
        state[2] = wrap_angle(yaw + 0.5 * float(action[2]))
        if min(math.dist(state[:2], left), math.dist(state[:2], right)) < 0.7:
            break
    else:
        pytest.fail(f"never got there: turns {np.round(turns, 2)}, at {np.round(state[:3], 2)}")
    assert turns[:3] == [1.0, 1.0, 1.0]  # round to the left, not back and forth


def test_a_body_that_cannot_step_sideways_keeps_its_go_cells_point_as_it_turns():
    policy = untrained()
    cfg = policy.config
    here = np.array([0.0, 0.0, 0.0, 1.65, 0.0, 0.0])
    turned = np.array([0.0, 0.0, 0.5, 1.65, 0.0, 0.0])  # turned on the spot
    policy.goal_logits = np.zeros(cfg.out_size**2)  # every cell scores the same: the go cell stays
    moved = {}
    for sidesteps in (True, False):
        policy.sidesteps, policy.kept_goal = sidesteps, None
        policy.keep_goal(here, cell_index(cfg, 3.0, 1.0))
        first = policy.kept_goal.copy()
        policy.keep_goal(turned, cell_index(cfg, 0.0, 3.0))
        moved[sidesteps] = math.dist(policy.kept_goal, first)
    assert 0.05 < moved[True] < cfg.out_cell  # re-read from the turned window (as it always was)
    assert moved[False] == 0.0  # the same point of the map


def test_teacher_labels_are_the_target_cell_in_the_body_frame():
    policy = untrained()
    cfg = policy.config
    forward, left = (a.ravel() for a in cell_centres(cfg))
    # body at the origin facing +y: a target 3 m ahead and 0.9 m to its right
    goal, gaze = teacher_cells(policy, np.array([0.0, 0.0, math.pi / 2]), np.array([0.9, 3.0, 0.5]))
    assert abs(forward[goal] - 3.0) <= cfg.out_cell / 2 and abs(left[goal] + 0.9) <= cfg.out_cell / 2  # fmt: skip
    assert gaze == goal  # within the look radius: look at it
    # 40 m behind: the window's back edge, straight behind; the look cell ~5 m towards it
    goal, gaze = teacher_cells(policy, np.zeros(3), np.array([-40.0, 0.0, 0.5]))
    assert forward[goal] == forward.min() and abs(left[goal]) <= cfg.out_cell / 2
    assert -cfg.gaze_radius <= forward[gaze] <= -cfg.gaze_radius + 2 * cfg.out_cell
    assert policy.disc[gaze] and not policy.disc[goal]
    # the choice cells map back to where they are
    state = np.array([1.0, 2.0, 0.3])
    xy = cell_point(cfg, state, goal)
    assert math.hypot(*(xy - state[:2])) == pytest.approx(math.hypot(forward[goal], left[goal]))


def test_exit_labels_lie_where_the_way_to_the_target_enters_unseen_space():
    """The default teacher's go label: on the student's own map, not at a target it cannot see."""
    from egoseek.learning.goal_train import EXIT_MIN
    from egoseek.learning.mapping import OccupancyMap

    policy = untrained()
    cfg = policy.config
    forward, left = (a.ravel() for a in cell_centres(cfg))
    env = SearchEnv(scene=[3], camera_height=1.65, randomize_height=False, height_noise=0.0, seed=1)
    obs, info = env.reset(seed=4)
    policy.reset(info)
    state, _ = policy.observe(obs, info)
    behind = info["state"][:2] - 8.0 * np.array([math.cos(info["state"][2]), math.sin(info["state"][2])])  # fmt: skip
    target = np.r_[behind, 0.5]  # 8 m behind the body, in space its first frame cannot see
    old, _ = teacher_cells(policy, info["state"], target, state, teacher="target")
    goal, gaze = teacher_cells(policy, info["state"], target, state, teacher="exit")
    assert forward[old] < -7.0  # the target's own cell
    distance = math.hypot(forward[goal], left[goal])
    assert EXIT_MIN - cfg.out_cell <= distance < 7.0  # short of it: where the unseen begins
    xy = cell_point(cfg, state, goal)
    fine = policy.smap.fine
    r, c = fine.cells(xy)
    near = fine.grid()[max(r - 6, 0) : r + 7, max(c - 6, 0) : c + 7]
    assert (near == OccupancyMap.UNKNOWN).any()  # at the frontier of what it saw
    assert policy.disc[gaze]
    # a target the student has sighted: its own cell again
    policy.smap.target_xyz = target
    goal, _ = teacher_cells(policy, info["state"], target, state, teacher="exit")
    assert goal == old


def test_the_policy_acts_from_its_body_sense_alone():
    policy = untrained()
    env = SearchEnv(scene=[3], camera_height=1.65, randomize_height=False, height_noise=0.0, seed=1,
                    max_steps=8)  # fmt: skip
    obs, info = env.reset(seed=4)
    policy.reset(info)
    with pytest.raises(PolicyError, match="odometry"):
        policy.act(obs, info={})  # no BodySense: refused, naming what is missing
    sensed = {"body": BodySense(odometry=info["body"].odometry, camera_height=1.65)}
    action = policy.act(obs, info=sensed)  # nothing of the simulator's but what the body senses
    assert action.shape == (5,) and np.all(np.abs(action) <= 1.0)
    twin = policy.fork()
    obs, *_, info = env.step(action)
    policy.act(obs, info=info)
    assert twin.smap.last_state is not None and policy.smap.last_state is not twin.smap.last_state
    assert set(policy.input_names) == set(INPUTS)


def test_zeroing_an_input_changes_what_the_network_gets():
    policy = untrained()
    env = SearchEnv(scene=[3], camera_height=1.65, randomize_height=False, height_noise=0.0, seed=1)
    obs, info = env.reset(seed=4)
    policy.reset(info)
    _, inputs = policy.observe(obs, info)
    zero_inputs(policy, ["depth", "map", "head"])
    policy.reset(info)
    _, zeroed = policy.observe(obs, info)
    assert inputs["map"].any() and not zeroed["map"].any() and not zeroed["depth"].any()
    assert inputs["depth"].any()
    np.testing.assert_array_equal(zeroed["vector"][:29], inputs["vector"][:29])  # mask kept
    with pytest.raises(ValueError, match="its inputs are depth, map"):
        zero_inputs(policy, ["hint"])  # the old policy's path hint: this one has none


def test_the_recipe_trains_resumes_to_the_same_weights_and_evaluates(tmp_path):
    whole, split = tmp_path / "whole", tmp_path / "split"
    summary = train_search(SMOKE, whole, seed=3, progress_bar=False)
    assert summary["iteration"] == SMOKE.rl_iterations and 0 <= summary["success"] <= 1
    assert (whole / "policy-imitation.pt").is_file()
    one = SearchRecipe.from_dict({**SMOKE.to_dict(), "rounds": 1, "rl_iterations": 0})
    train_search(one, split, seed=3, progress_bar=False)
    with pytest.raises(PolicyError, match="another search recipe"):
        train_search(SMOKE, split, seed=3, resume=True, progress_bar=False)
    # the same recipe, resumed after its first round (as after a kill at a round's end) ...
    state = torch.load(split / "checkpoint.pt", weights_only=True)
    state["recipe"] = {**SMOKE.to_dict(), "rl_iterations": 0}
    del state["recipe"]["net"]["go_keep"]  # written before a field was added: it takes its default
    torch.save(state, split / "checkpoint.pt")
    train_search(SearchRecipe.from_dict({**SMOKE.to_dict(), "rl_iterations": 1}), split, seed=3,
                 resume=True, progress_bar=False)  # fmt: skip
    # ... and given one more RL iteration: the weights of the uninterrupted run
    train_search(SMOKE, split, seed=3, resume=True, progress_bar=False)
    a = torch.load(whole / "policy.pt", weights_only=True)["net"]
    b = torch.load(split / "policy.pt", weights_only=True)["net"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    imitation = torch.load(whole / "policy-imitation.pt", weights_only=True)["net"]
    assert not all(torch.equal(a[k], imitation[k]) for k in a)  # RL changed the weights
    policy = load_policy(whole / "policy.pt")
    assert isinstance(policy, GoalMapPolicy)
    result = evaluate(policy, episodes=1, split="held-out", homes=1, progress=False,
                      odometry_noise=(0.02, 0.02))  # fmt: skip
    assert 0.0 <= result["success_rate"] <= 1.0 and result["mean_steps"] > 0


def test_ppo_starts_from_a_trained_searchers_weights(tmp_path, capsys):
    """``--from-policy``: the PPO iterations start from a trained searcher's weights, with no
    imitation; ``policy-imitation.pt`` is those weights unchanged, and RL moves them."""
    imitated = SearchRecipe.from_dict({**SMOKE.to_dict(), "rl_iterations": 0})
    train_search(imitated, tmp_path / "a", seed=3, progress_bar=False)
    source, run = tmp_path / "a" / "policy.pt", tmp_path / "b"
    recipe = start_from_policy(source, SMOKE, run)
    assert recipe.rounds == imitated.rounds and recipe.rl_iterations == SMOKE.rl_iterations
    summary = train_search(recipe, run, resume=True, progress_bar=False)
    assert summary["iteration"] == SMOKE.rl_iterations and not (run / "dataset.npz").exists()
    given = torch.load(source, weights_only=True)["net"]
    kept = torch.load(run / "policy-imitation.pt", weights_only=True)["net"]
    tuned = torch.load(run / "policy.pt", weights_only=True)["net"]
    assert all(torch.equal(given[k], kept[k]) for k in given)
    assert not all(torch.equal(given[k], tuned[k]) for k in given)
    full = json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])
    assert full["minibatches"] > 1  # the policy's iteration (after the value's warm-up)
    # a KL no update stays under (and the distance term read as progress, goal_rl.py)
    held = dataclasses.replace(SMOKE, rl_target_kl=1e-12, rl_distance_reward="progress")
    train_search(start_from_policy(source, held, tmp_path / "e"), tmp_path / "e", resume=True,
                 progress_bar=False)  # fmt: skip
    stopped = json.loads((tmp_path / "e" / "metrics.jsonl").read_text().splitlines()[-1])
    assert stopped["minibatches"] == 1  # the first (the policy that played) is the only one
    with pytest.raises(FileExistsError, match="--resume"):
        start_from_policy(source, SMOKE, run)
    with pytest.raises(PolicyError, match="is not this recipe's"):
        start_from_policy("search", SMOKE, tmp_path / "c")  # the shipped, larger network
    from egoseek.cli import main

    base = ["train", "--recipe", "search", "--out", str(tmp_path / "d"), "--no-progress"]
    for argv, message in ((base + ["--from-policy", str(source), "--resume"], "give one"),
                          (base + ["--from-policy", "planner"], "not a --recipe search policy"),
                          (base + ["--rl-lr", "2"], "--rl-lr must be in (0, 1), got 2.0"),
                          (base + ["--rl-target-kl", "-1"], "--rl-target-kl must be in [0, 1)"),
                          (base + ["--rl-epochs", "0"], "--rl-epochs must be positive, got 0"),
                          ([*base[:2], "cpu", *base[3:], "--from-policy", "search"],
                           "--from-policy: only --recipe search takes these")):  # fmt: skip
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "d").exists()  # nothing written by a refused run


def test_files_that_are_not_its_policy_fail_with_one_line(tmp_path):
    (tmp_path / "weights.pt").write_bytes(b"not a torch file")
    with pytest.raises(PolicyError, match="is not a torch file"):
        load_policy(tmp_path / "weights.pt")
    torch.save({"format": "egoseek-goal-policy/1", "config": GoalNetConfig().to_dict()},
               tmp_path / "partial.pt")  # fmt: skip
    with pytest.raises(PolicyError, match=r"needs \['net'\]"):
        load_policy(tmp_path / "partial.pt")
    small = GoalNetConfig(channels=(8, 16, 32))
    net = build_net(small)
    payload = {"format": "egoseek-goal-policy/1", "config": GoalNetConfig().to_dict(),
               "net": net.state_dict()}  # fmt: skip
    torch.save(payload, tmp_path / "other.pt")
    with pytest.raises(PolicyError, match="do not fit this version's goal network"):
        load_policy(tmp_path / "other.pt")
    torch.save({"format": "something/else"}, tmp_path / "foreign.pt")
    with pytest.raises(PolicyError, match="found 'something/else'"):
        load_policy(tmp_path / "foreign.pt")
    torch.save({"hello": 1}, tmp_path / "checkpoint.pt")
    with pytest.raises(PolicyError, match="expected a 'egoseek-search-checkpoint/1'"):
        train_search(SMOKE, tmp_path, resume=True, progress_bar=False)


def test_egoseek_train_recipe_search_from_the_command_line(tmp_path, capsys):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "egoseek", "train", "--recipe", "search", "--out", str(out),
           "--rounds", "1", "--episodes-per-round", "1", "--updates-per-round", "2",
           "--rl-iterations", "0", "--homes", "1", "--no-progress",
           "--threads", "1"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert report["round"] == 1 and (out / "policy.pt").is_file() and (out / "tb").is_dir()
    assert (out / "policy-imitation.pt").is_file()
    # the refusals, in-process (the same main() the console script runs; nothing is trained)
    from egoseek.cli import main

    args = cmd[3:]
    other = [a if a != "search" else "cpu" for a in args] + ["--teacher", "exit"]
    for argv, message in ((args[:-2] + ["--steps", "5"], "--recipe search takes --rounds"),
                          (args + ["--homes", "0"], "--homes must be positive"),
                          (args + ["--workers", "0"], "--workers must be 1 or more, got 0"),
                          (other, "--teacher: only --recipe search takes these")):  # fmt: skip
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err


def test_the_shipped_searcher_loads_and_searches_from_its_body_sense():
    policy = load_policy("search")
    assert isinstance(policy, GoalMapPolicy) and policy.meta["recipe"] == "search"
    payload = torch.load(policy.source, weights_only=True)  # tensors and plain values only
    assert payload["format"] == "egoseek-goal-policy/1"
    env = SearchEnv(scene=[1000], camera_height=1.65, randomize_height=False, height_noise=0.0,
                    seed=0, max_steps=5, odometry_noise=(0.02, 0.02))  # fmt: skip
    obs, info = env.reset(seed=2)
    policy.reset(info)
    for _ in range(5):
        action = policy.act(obs, info={"body": info["body"]})  # the body's noisy odometry only
        obs, *_, info = env.step(action)
    assert policy.last_choice is not None and policy.disc[policy.last_choice["gaze"]]
    ablation = load_policy("search-nohead")  # its head-locked twin (the section 6.2 row)
    assert not ablation.head_enabled and ablation.locked_head == (-0.35, 0.0)


def test_a_head_locked_searcher_is_evaluated_with_its_head_where_it_was_trained():
    from egoseek.learning.evaluate import eval_env

    recipe = SearchRecipe(locked_tilt=-0.35)
    torch.manual_seed(0)
    policy = GoalMapPolicy(policy_payload(build_net(recipe.net), recipe, rounds=0, seed=0,
                                          wall_s=0.0))  # fmt: skip
    assert not policy.head_enabled and policy.locked_head == (-0.35, 0.0)
    env = eval_env(policy, camera_height=1.65, placement="no-cabinets", split="held-out", homes=1)
    obs, info = env.reset(seed=1)
    np.testing.assert_allclose(obs["head"], [-0.35, 0.0], atol=1e-6)  # not level: sees tables
    policy.reset(info)
    action = policy.act(obs, info=info)
    assert np.all(action[3:] == 0.0)
    obs, *_ = env.step(np.ones(5, np.float32))  # head actions are ignored by the locked body
    np.testing.assert_allclose(obs["head"], [-0.35, 0.0], atol=1e-6)


def test_the_value_regression_leaves_the_heatmaps_features_alone():
    """RL's value head reads the trunk detached: its loss moves only its own weights."""
    recipe = SMOKE
    net = build_net(recipe.net)
    cfg = recipe.net
    maps = torch.rand(2, 6, cfg.map_size, cfg.map_size)
    depth = torch.rand(2, 1, cfg.depth_size, cfg.depth_size)
    vector = torch.rand(2, cfg.vector_size)
    goal, gaze, value = net(maps, depth, vector)
    (value**2).sum().backward()
    trunk = [p.grad for name, p in net.named_parameters() if not name.startswith("value.")]
    head = [p.grad for name, p in net.named_parameters() if name.startswith("value.")]
    assert all(g is None or not g.any() for g in trunk)
    assert all(g is not None and g.any() for g in head)
    net.zero_grad()
    goal.sum().backward()  # the heatmaps do reach the trunk
    assert any(p.grad is not None and p.grad.any() for name, p in net.named_parameters()
               if name.startswith("down1."))  # fmt: skip


def test_the_progress_reading_of_equation_2_rewards_distance_gained_in_view():
    from egoseek.learning.goal_rl import progress_reward
    from egoseek.sim.task import SearchEnv

    written = SearchEnv.reward(False, 2.0, True, 0)  # -2 m in view, the live penalty
    assert written == pytest.approx(-2.1)
    assert progress_reward(written, 2.0, 2.2, True) == pytest.approx(0.2 - 0.1)  # 0.2 m nearer
    assert progress_reward(written, 2.0, 1.9, True) == pytest.approx(-0.1 - 0.1)  # 0.1 m back
    unseen = SearchEnv.reward(False, 2.0, False, 0)
    assert progress_reward(unseen, 2.0, 2.2, False) == unseen  # out of view: as written
    found = SearchEnv.reward(True, 0.4, True, 0)
    assert progress_reward(found, 0.4, 0.6, True) == pytest.approx(10.0 + 0.2 - 0.1)
    with pytest.raises(ValueError, match="rl_distance_reward must be one of"):
        SearchRecipe(rl_distance_reward="distance")  # refused before a run, not at its RL phase
