"""The search recipe's episodes over Ray workers (learning/goal_collect.py, docs/scale.md): a
local Ray of 2 workers for the module, real processes; every result is compared with the serial
one, bit for bit."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import torch

ray = pytest.importorskip("ray")  # the `test` extra installs it

from test_scale import descendants, wait_for_episode_worker  # noqa: E402

from egoseek.learning.goal_collect import Collector  # noqa: E402
from egoseek.learning.goal_policy import GoalMapPolicy, build_net  # noqa: E402
from egoseek.learning.goal_run import train_search  # noqa: E402
from egoseek.learning.goal_train import (  # noqa: E402
    SMOKE,
    make_search_env,
    policy_payload,
)
from egoseek.learning.workers import ray_pool  # noqa: E402

RECIPE = dataclasses.replace(SMOKE, train_homes=2, episodes_per_round=3, rl_episodes=3,
                             max_steps=10)  # fmt: skip
"""Tiny, but with all three odometry noises to draw from and student steps in round 1."""
CLI = ["train", "--recipe", "search", "--rounds", "1", "--episodes-per-round", "2",
       "--updates-per-round", "2", "--rl-iterations", "0", "--homes", "1", "--threads", "1",
       "--no-progress"]  # fmt: skip
"""The real network and episode length (100 steps: long enough to kill a worker mid-episode)."""


@pytest.fixture(autouse=True)
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as in every worker: the same float results
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def pool():
    with ray_pool(2) as pool:
        yield pool


def student(seed: int = 0) -> GoalMapPolicy:
    torch.manual_seed(seed)
    net = build_net(RECIPE.net)
    return GoalMapPolicy(policy_payload(net, RECIPE, rounds=0, seed=seed, wall_s=0.0))


def test_a_round_and_a_rollout_over_workers_are_the_serial_ones(pool):
    """Round 1 (teacher and student steps mixed) and a PPO rollout with 2 and 3 episodes in
    flight on 2 workers: the same arrays as in this process, and the same stats."""
    policy, env = student(), make_search_env(RECIPE, 0)
    serial = Collector(policy, env, RECIPE, 0)
    data, stats = serial.dagger_round(1)
    rollout = serial.rollout(0)
    assert 0 < stats["teacher_share"] < 1 and len(set(rollout.goal)) > 1
    for workers in (2, 3):
        over = Collector(policy, env, RECIPE, 0, dataclasses.replace(pool, workers=workers))
        their_data, their_stats = over.dagger_round(1)
        assert their_stats == stats, workers
        assert data.keys() == their_data.keys()
        for key in data:
            np.testing.assert_array_equal(their_data[key], data[key], err_msg=key)
        theirs = over.rollout(0)
        assert (theirs.successes, theirs.episodes) == (rollout.successes, rollout.episodes)
        for field in ("goal", "gaze", "logp", "value", "reward", "done", "terminal"):
            np.testing.assert_array_equal(getattr(theirs, field), getattr(rollout, field), field)
        for key in rollout.inputs:
            np.testing.assert_array_equal(theirs.inputs[key], rollout.inputs[key], key)
    env.close()


def test_training_over_workers_resumed_gives_the_serial_weights(pool, tmp_path):
    """DAgger and PPO over 2 workers, interrupted after round 1 and resumed: the serial run's
    dataset and weights."""
    whole, split = tmp_path / "whole", tmp_path / "split"
    train_search(RECIPE, whole, seed=3, progress_bar=False)
    first = dataclasses.replace(RECIPE, rounds=1, rl_iterations=0)
    train_search(first, split, seed=3, progress_bar=False, pool=pool)
    state = torch.load(split / "checkpoint.pt", weights_only=True)  # as if killed after round 1
    state["recipe"] = dataclasses.replace(RECIPE, rl_iterations=0).to_dict()
    torch.save(state, split / "checkpoint.pt")
    train_search(RECIPE, split, seed=3, resume=True, progress_bar=False, pool=pool)
    with np.load(whole / "dataset.npz") as a, np.load(split / "dataset.npz") as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    a = torch.load(whole / "policy.pt", weights_only=True)
    b = torch.load(split / "policy.pt", weights_only=True)
    assert a["rl_iterations"] == b["rl_iterations"] == RECIPE.rl_iterations
    assert all(torch.equal(a["net"][k], b["net"][k]) for k in a["net"])


@pytest.fixture(scope="module")
def serial_cli(tmp_path_factory):
    """``train --recipe search --workers 1`` in a fresh process: its run folder, and the Ray
    modules it imported."""
    out = tmp_path_factory.mktemp("serial") / "run"
    code = ("import json, sys\nfrom egoseek.cli import main\n"
            f"assert main({[*CLI, '--out', str(out), '--workers', '1']!r}) == 0\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'ray')))")  # fmt: skip
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return out, json.loads(run.stdout.splitlines()[-1])


def test_one_worker_trains_in_this_process_without_importing_ray(serial_cli):
    out, ray_modules = serial_cli
    assert ray_modules == [] and (out / "policy.pt").is_file()


def test_a_worker_killed_mid_round_has_its_episode_rerun_and_the_run_is_the_serial_one(
    serial_cli, tmp_path
):
    """``train --recipe search --workers 2``; one worker killed (kill -9) while it plays an
    episode: the episode is played again, the command exits 0 and says so, and the dataset and
    weights are the serial run's."""
    reference, _ = serial_cli
    out = tmp_path / "run"
    cli = subprocess.Popen([sys.executable, "-m", "egoseek", *CLI, "--out", str(out),
                            "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)  # fmt: skip
    try:
        victim = wait_for_episode_worker(lambda pid, pgid: pid in descendants(cli.pid))
        os.kill(victim, signal.SIGKILL)
        stdout, stderr = cli.communicate(timeout=300)
    finally:
        cli.kill()
    assert cli.returncode == 0, stderr
    assert "re-ran 1 episode elsewhere" in stderr, stderr
    assert json.loads(stdout.strip().splitlines()[-1])["round"] == 1
    with np.load(reference / "dataset.npz") as a, np.load(out / "dataset.npz") as b:
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    a = torch.load(reference / "policy.pt", weights_only=True)["net"]
    b = torch.load(out / "policy.pt", weights_only=True)["net"]
    assert all(torch.equal(a[k], b[k]) for k in a)
