"""ObservationHistory: the one observation history SearchEnv, the replanner and the policy server
keep (newest frame first, an episode's start filled with its first frame)."""

import numpy as np

from egoseek.sim.observation import ObservationHistory


def frame(value: float) -> np.ndarray:
    return np.full((4, 4), value, np.float32)


def test_a_history_starts_filled_and_pushes_newest_first():
    history = ObservationHistory.start(frame(0), np.zeros(29), (-0.3, 0.2), k=3)
    first = history.observation()
    np.testing.assert_array_equal(first["depth"], np.stack([frame(0)] * 3))
    np.testing.assert_array_equal(first["head"], np.array([-0.3, 0.2], np.float32))
    for value in (1, 2, 3):
        history.push(frame(value), np.full(29, value), (0.0, value))
    obs = history.observation()
    np.testing.assert_array_equal(obs["depth"], np.stack([frame(3), frame(2), frame(1)]))
    np.testing.assert_array_equal(obs["mask"], np.full(29, 3, np.float32))
    np.testing.assert_array_equal(obs["head"], np.array([0.0, 3.0], np.float32))
    assert all(v.dtype == np.float32 for v in obs.values())


def test_copies_and_observations_do_not_share_arrays():
    history = ObservationHistory.start(frame(0), np.zeros(29), (0.0, 0.0), k=2)
    imagined = history.copy()
    imagined.push(frame(9), np.ones(29), (0.1, 0.1))
    np.testing.assert_array_equal(history.frames, np.stack([frame(0)] * 2))  # real one untouched
    obs = history.observation()
    obs["depth"][:] = 5.0
    np.testing.assert_array_equal(history.frames, np.stack([frame(0)] * 2))
