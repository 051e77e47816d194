"""A replay buffer that stores each depth frame once, as uint8.

The observation holds the last K depth frames (newest first). Storing stacked float32
observations for both ``obs`` and ``next_obs`` costs ``2 * K * 4 = 40`` times more memory than one
uint8 frame per step; for the paper's 100k buffer of 100x100 frames that is 40 GB against 1 GB
(too much for any machine here). So the buffer keeps a stream of steps, one slot per observation, and
rebuilds the K-frame stacks at sampling time from the slots before it. A slot records which
step of its episode it is, so stacks never reach into the previous episode: before an episode's
first frame the stack repeats that first frame, exactly like SearchEnv's history at reset.

Slots are addressed by an absolute counter ``a`` (slot ``a % capacity``); the live window is
``[written - capacity, written)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .memory import VECTOR


def to_uint8(depth: np.ndarray) -> np.ndarray:
    """Quantise depth in [0, 1] to uint8 (5 m / 255 = 2 cm steps)."""
    return np.clip(np.rint(np.asarray(depth, np.float32) * 255.0), 0, 255).astype(np.uint8)


def resize_depth(depth: np.ndarray, size: int) -> np.ndarray:
    """``[K, S, S]`` -> ``[K, size, size]`` by area averaging (down) or bilinear (up): a policy
    takes frames of any square size at the side it was trained on (the field of view is kept)."""
    if depth.shape[-1] == size:
        return depth
    import torch
    import torch.nn.functional as F

    t = torch.as_tensor(np.ascontiguousarray(depth, np.float32))[None]
    mode = "area" if depth.shape[-1] > size else "bilinear"
    kwargs = {} if mode == "area" else {"align_corners": False}
    return F.interpolate(t, size=(size, size), mode=mode, **kwargs)[0].numpy()


@dataclass
class Batch:
    """Sampled transitions; depth stacks are uint8 ``[B, K, S, S]`` (crop them before use)."""

    depth: np.ndarray
    mask: np.ndarray
    head: np.ndarray
    action: np.ndarray  # the action executed (what the critic learns from)
    expert: np.ndarray  # the teacher's action for this observation (demonstrations; else = action)
    reward: np.ndarray
    done: np.ndarray  # 1.0 where the episode terminated (not truncated): no bootstrap
    next_depth: np.ndarray
    next_mask: np.ndarray
    next_head: np.ndarray
    demo: np.ndarray  # True for demonstration transitions
    memory: np.ndarray  # packed egocentric maps [B, M, M] (M = 0 without memory)
    next_memory: np.ndarray
    memory_vector: np.ndarray  # the memory's vector [B, W] (memory.vector_width; 0 without)
    next_memory_vector: np.ndarray
    prev_action: np.ndarray  # the action before this observation (zeros at an episode's start)


class FrameReplay:
    """Circular buffer of observation slots; ``add_reset`` then ``add_step`` per env step.

    ``capacity`` slots of ``frame_size x frame_size`` uint8 frames (and, with ``memory_size``, of
    packed ``memory_size x memory_size`` maps, see memory.py). Demonstrations live in a buffer of
    their own (``is_demo=True``, see ``train.py``) so that they are never overwritten.
    """

    def __init__(self, capacity: int, frame_size: int, history: int, mask_dim: int = 29,
                 is_demo: bool = False, memory_size: int = 0,
                 memory_vector_dim: int = len(VECTOR)):  # fmt: skip
        self.capacity = int(capacity)
        self.history = int(history)
        self.is_demo = bool(is_demo)
        self.frame = np.zeros((capacity, frame_size, frame_size), np.uint8)
        self.mask = np.zeros((capacity, mask_dim), np.float32)
        self.head = np.zeros((capacity, 2), np.float32)
        self.memory = np.zeros((capacity, memory_size, memory_size), np.uint8)
        self.memory_vector = np.zeros(
            (capacity, memory_vector_dim if memory_size else 0), np.float32
        )
        self.action = np.zeros((capacity, 5), np.float32)
        self.expert = np.zeros((capacity, 5), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.done = np.zeros(capacity, np.float32)
        self.has_next = np.zeros(capacity, bool)  # slot a has a transition to slot a + 1
        self.ep_step = np.zeros(capacity, np.int64)  # step of the slot within its episode
        self.written = 0  # absolute count of slots ever written
        self._step = 0  # current episode's step counter

    def __len__(self) -> int:
        return min(self.written, self.capacity)

    # -- writing -----------------------------------------------------------------------------

    def _write_obs(self, frame, mask, head, memory) -> None:
        i = self.written % self.capacity
        if memory is not None:  # (packed map, vector)
            self.memory[i], self.memory_vector[i] = memory
        self.frame[i] = frame
        self.mask[i] = mask
        self.head[i] = head
        self.ep_step[i] = self._step
        self.has_next[i] = False
        self.written += 1

    def add_reset(self, frame: np.ndarray, mask: np.ndarray, head: np.ndarray,
                  memory: np.ndarray | None = None) -> None:  # fmt: skip
        """The first observation of an episode; ``frame`` is the newest uint8 frame ``[S, S]``,
        ``memory`` the packed map (recipes with memory)."""
        self._step = 0
        self._write_obs(frame, mask, head, memory)

    def add_step(
        self,
        action: np.ndarray,
        reward: float,
        terminated: bool,
        frame: np.ndarray,
        mask: np.ndarray,
        head: np.ndarray,
        expert: np.ndarray | None = None,
        memory: np.ndarray | None = None,
    ) -> None:
        """The action taken in the last observation, its reward, and the observation it led to;
        ``expert`` is what a teacher would have done there (DAgger labels; default: ``action``)."""
        if self.written == 0:
            raise RuntimeError("FrameReplay.add_step before add_reset: start each episode with it")
        i = (self.written - 1) % self.capacity
        self.action[i] = action
        self.expert[i] = action if expert is None else expert
        self.reward[i] = reward
        self.done[i] = float(terminated)
        self.has_next[i] = True
        self._step += 1
        self._write_obs(frame, mask, head, memory)

    # -- reading -----------------------------------------------------------------------------

    def stack(self, absolute: np.ndarray) -> np.ndarray:
        """The K-frame stacks ``[N, K, S, S]`` (newest first) ending at the given slots."""
        back = np.minimum(
            np.arange(self.history)[None, :], self.ep_step[absolute % self.capacity][:, None]
        )
        return self.frame[(absolute[:, None] - back) % self.capacity]

    def valid(self, absolute: np.ndarray) -> np.ndarray:
        """Slots that start a full transition whose whole stack is still in the window."""
        slot = absolute % self.capacity
        oldest_needed = absolute - np.minimum(self.history - 1, self.ep_step[slot])
        return (
            self.has_next[slot]
            & (absolute + 1 < self.written)
            & (oldest_needed >= self.written - self.capacity)
            & (absolute >= 0)
        )

    def sample_indices(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` valid absolute slot indices, uniformly (rejection sampling)."""
        low = max(0, self.written - self.capacity)
        if self.written - low < 2:
            raise ValueError("FrameReplay.sample: the buffer holds no complete transition yet")
        picked: list[np.ndarray] = []
        count = 0
        for _ in range(1000):
            a = rng.integers(low, self.written - 1, size=2 * n)
            a = a[self.valid(a)]
            picked.append(a)
            count += a.size
            if count >= n:
                return np.concatenate(picked)[:n]
        raise ValueError("FrameReplay.sample: could not find valid transitions")

    def sample(self, rng: np.random.Generator, n: int) -> Batch:
        a = self.sample_indices(rng, n)
        s, s1 = a % self.capacity, (a + 1) % self.capacity
        return Batch(
            depth=self.stack(a),
            mask=self.mask[s],
            head=self.head[s],
            action=self.action[s],
            expert=self.expert[s],
            reward=self.reward[s],
            done=self.done[s],
            next_depth=self.stack(a + 1),
            next_mask=self.mask[s1],
            next_head=self.head[s1],
            demo=np.full(len(a), self.is_demo),
            memory=self.memory[s],
            next_memory=self.memory[s1],
            memory_vector=self.memory_vector[s],
            next_memory_vector=self.memory_vector[s1],
            prev_action=np.where(
                self.ep_step[s][:, None] > 0, self.action[(a - 1) % self.capacity], 0
            ).astype(np.float32),
        )

    # -- checkpoints -------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """Everything needed to resume; only the live part of the arrays is saved."""
        n = len(self)
        arrays = {k: getattr(self, k)[:n].copy() for k in self._ARRAYS}
        return {"arrays": arrays, "written": self.written, "step": self._step}

    def load_state_dict(self, state: dict) -> None:
        for k, v in state["arrays"].items():
            getattr(self, k)[: len(v)] = v
        self.written = int(state["written"])
        self._step = int(state["step"])

    _ARRAYS = ("frame", "mask", "head", "memory", "memory_vector", "action", "expert", "reward",
               "done", "has_next", "ep_step")  # fmt: skip


def concat_batches(a: Batch, b: Batch) -> Batch:
    """One batch from two (online and demonstration samples)."""
    return Batch(**{k: np.concatenate([getattr(a, k), getattr(b, k)]) for k in a.__dict__})


def random_crop(stacks: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
    """Crop ``[B, K, S, S]`` to ``[B, K, size, size]`` at one random offset per sample (CURL)."""
    b, k, s, _ = stacks.shape
    if size == s:
        return stacks
    y0 = rng.integers(0, s - size + 1, size=b)
    x0 = rng.integers(0, s - size + 1, size=b)
    rows = (y0[:, None] + np.arange(size))[:, None, :, None]
    cols = (x0[:, None] + np.arange(size))[:, None, None, :]
    return stacks[np.arange(b)[:, None, None, None], np.arange(k)[None, :, None, None], rows, cols]


def center_crop(stacks: np.ndarray, size: int) -> np.ndarray:
    """The evaluation-time crop: the middle ``size x size`` of the last two axes."""
    s = stacks.shape[-1]
    top = (s - size) // 2
    return stacks[..., top : top + size, top : top + size]
