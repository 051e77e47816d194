"""Policy and training files are loaded with weights_only=True: a pickle that would run code is
refused with one line before it runs anything; numpy arrays in checkpoints still load."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from egoseek.learning.checkpoint import UnsafeCheckpointError, load_checkpoint
from egoseek.learning.policy import PolicyError, load_policy


class _RunsCode:
    """Unpickling this calls ``os.system``: what a crafted policy.pt does."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture
def crafted(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "policy.pt"
    torch.save({"format": "egoseek-policy/1", "payload": _RunsCode(str(marker))}, path)
    return path, marker


def test_a_pickle_that_would_run_code_is_refused_before_it_runs(crafted):
    path, marker = crafted
    with pytest.raises(UnsafeCheckpointError) as info:
        load_checkpoint(path)
    assert "system" in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(PolicyError, match="was refused: it asks to load .*system"):
        load_policy(str(path))
    assert not marker.exists()


def test_the_cli_refuses_it_with_one_line_and_no_traceback(crafted):
    path, marker = crafted
    result = subprocess.run(
        [sys.executable, "-m", "egoseek", "eval", "--policy", str(path), "--episodes", "1"],
        capture_output=True, text=True, timeout=120, env={**os.environ, "OMP_NUM_THREADS": "1"},
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "was refused" in result.stderr
    assert result.stderr.strip().count("\n") == 0, result.stderr
    assert not marker.exists()


def test_checkpoints_with_numpy_arrays_and_tensors_load(tmp_path):
    state = {
        "arrays": {
            "frame": np.arange(24, dtype=np.uint8).reshape(2, 3, 4),
            "reward": np.linspace(0, 1, 5, dtype=np.float32),
            "done": np.array([True, False]),
            "empty": np.zeros(0, np.float64),
        },
        "scalar": np.float64(0.25),
        "weights": {"w": torch.ones(3, 2)},
        "rng": np.random.default_rng(3).bit_generator.state,
    }
    path = tmp_path / "checkpoint.pt"
    torch.save(state, path)
    loaded = load_checkpoint(path)
    for key, value in state["arrays"].items():
        np.testing.assert_array_equal(loaded["arrays"][key], value)
        assert loaded["arrays"][key].dtype == value.dtype
    assert loaded["scalar"] == 0.25 and torch.equal(loaded["weights"]["w"], torch.ones(3, 2))
    assert loaded["rng"] == state["rng"]


def test_the_shipped_policies_load():
    from egoseek.learning.goal_policy import GoalMapPolicy
    from egoseek.learning.policy import DEFAULT_POLICY, LearnedPolicy

    assert DEFAULT_POLICY.name == "search.pt"
    for name in ("search", "default"):  # default: another name for the shipped searcher
        assert isinstance(load_policy(name), GoalMapPolicy)
    clone = load_policy("planner-clone")  # the default before it, kept for comparison
    assert isinstance(clone, LearnedPolicy) and "hint" in clone.input_names
