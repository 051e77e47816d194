"""``egoseek eval --zero-input`` and ``--odometry-noise``: what a row of the ablation table runs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from egoseek.learning.ablation import OBSERVATION_INPUTS, input_names, zero_inputs
from egoseek.learning.policy import load_policy
from egoseek.sim.task import SearchEnv


def test_the_planner_clone_zeroes_inputs_of_its_network_only():
    policy = load_policy("planner-clone")  # the CPU recipe's network: its vector has the hint
    assert input_names(policy) == ("depth", "mask", "head", "map", "target", "blocked", "hint",
                                   "prev_action")  # fmt: skip
    env = SearchEnv(scene=1, randomize_height=False, camera_height=1.65, height_noise=0.0)
    obs, info = env.reset(seed=3)
    policy.reset(info)
    full = policy.prepare(obs, info)
    zero_inputs(policy, ["hint", "depth"])
    policy.reset(info)
    zeroed = policy.prepare(obs, info)
    assert not zeroed["depth"].any() and full["depth"].any()
    np.testing.assert_array_equal(zeroed["memory"], full["memory"])  # the map is still built
    assert not zeroed["memory_vector"][5:].any() and full["memory_vector"][5:].any()
    np.testing.assert_array_equal(zeroed["memory_vector"][:5], full["memory_vector"][:5])


def test_a_policy_without_a_network_sees_a_zeroed_observation():
    planner = load_policy("planner")
    assert input_names(planner) == OBSERVATION_INPUTS
    blind = zero_inputs(planner, ["odometry", "mask"])
    env = SearchEnv(scene=1, randomize_height=False, camera_height=1.65, height_noise=0.0)
    obs, info = env.reset(seed=3)
    blind.reset(info)
    for _ in range(3):
        obs, *_, info = env.step(blind.act(obs, info=info))
    assert np.array_equal(planner.memory.last_state[:3], np.zeros(3))  # it never seemed to move
    with pytest.raises(ValueError, match="its inputs are depth, mask, head, odometry"):
        zero_inputs(planner, ["map"])


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True,
                          text=True, timeout=120)  # fmt: skip


def test_eval_flags_run_and_refuse_bad_values_in_one_line():
    done = run_cli("eval", "--policy", "planner", "--episodes", "1", "--json", "--no-progress",
                   "--zero-input", "mask", "--odometry-noise", "0.02,0.02")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert '"episodes": 1' in done.stdout
    bad = run_cli("eval", "--policy", "planner", "--episodes", "1", "--zero-input", "hint")
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1
    assert "its inputs are depth, mask, head, odometry" in bad.stderr
    bad = run_cli("eval", "--policy", "planner", "--episodes", "1", "--odometry-noise", "2cm")
    assert bad.returncode == 2 and "XY,YAW" in bad.stderr and bad.stderr.count("\n") == 1



def test_executor_overrides_are_fields_of_their_type(capsys):
    from egoseek.cli import main
    from egoseek.learning.executor import parse_overrides

    for executor, message in (("stride=1", "planner has no executor"),
                              ("strde=1", "'strde=1': expected NAME=VALUE")):  # fmt: skip
        policy = "planner" if executor == "stride=1" else "search"
        assert main(["eval", "--policy", policy, "--episodes", "1", "--executor", executor]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err

    assert parse_overrides("closer_after=1000, stride=0.5,lateral=false") == {
        "closer_after": 1000, "stride": 0.5, "lateral": False}  # fmt: skip
    assert parse_overrides("") == {}
    for bad in ("closer_after=1.5", "stride", "lateral=maybe"):
        with pytest.raises(ValueError, match="closer_after|stride|lateral"):
            parse_overrides(bad)
