"""The observation a searcher acts on, kept over an episode: ``ObservationHistory``.

A policy sees the K newest depth frames (newest first), the newest mask's features and the head's
``[tilt, pan]`` (``SearchEnv``'s observation). Three loops keep it: ``SearchEnv``, the replanner
(its real history and the copies it imagines with) and the policy server (frames from
``camera/depth``). They keep it with this one class, so a policy trained in the env sees the same
observation of the same frames in the graph: an episode's history starts filled with its first
frame, and each new frame pushes the oldest out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ObservationHistory:
    """The K newest depth frames ``[K, S, S]`` (newest first), the newest mask's features
    ``[29]`` and the head's ``[tilt, pan]``, all float32."""

    frames: np.ndarray
    mask: np.ndarray
    head: np.ndarray

    @classmethod
    def start(cls, depth: np.ndarray, mask_features: np.ndarray, head: np.ndarray,
              k: int) -> ObservationHistory:  # fmt: skip
        """An episode's first observation: its first frame ``[S, S]`` ``k`` times."""
        frames = np.repeat(np.asarray(depth, np.float32)[None], int(k), axis=0)
        return cls(frames, np.asarray(mask_features, np.float32), np.asarray(head, np.float32))

    def push(self, depth: np.ndarray, mask_features: np.ndarray, head: np.ndarray) -> None:
        """A new frame ``[S, S]`` (it becomes the newest; the oldest leaves), seen with
        ``mask_features`` at ``head``."""
        self.frames = np.concatenate([np.asarray(depth, np.float32)[None], self.frames[:-1]])
        self.mask = np.asarray(mask_features, np.float32)
        self.head = np.asarray(head, np.float32)

    def copy(self) -> ObservationHistory:
        """An independent copy (what the replanner imagines with)."""
        return ObservationHistory(self.frames.copy(), self.mask.copy(), self.head.copy())

    def observation(self) -> dict[str, np.ndarray]:
        """The policy's observation: ``depth [K, S, S]``, ``mask [29]``, ``head [tilt, pan]``
        (copies: a policy may keep them)."""
        return {"depth": self.frames.copy(), "mask": self.mask.copy(), "head": self.head.copy()}
