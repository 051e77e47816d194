"""Frames into an mp4 (H.264 through imageio-ffmpeg): :class:`VideoWriter`, :func:`write_video`.

Apart from the drawing (``frames``) because it needs none of it: any ``[H, W, 3]`` uint8
pictures can be written.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np


class VideoWriter:
    """Frames into an mp4 (H.264 through imageio-ffmpeg), one at a time; ``with`` closes it.

    The file is opened at the first frame (no frames, no file). Every frame must have the
    first one's size; odd sides are padded to even pixels, as H.264 needs.
    """

    def __init__(self, path: str | Path, fps: float = 10.0):
        self.path, self.fps = Path(path), float(fps)
        self.frames = 0
        self._writer = None
        self._shape: tuple | None = None

    def append(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame, np.uint8)[:, :, :3]
        if self._shape is None:
            self._open(frame.shape)
        elif frame.shape != self._shape:
            raise ValueError(f"frame {self.frames} is {frame.shape}, the video is {self._shape}")
        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        self._writer.append_data(frame)
        self.frames += 1

    def _open(self, shape: tuple) -> None:
        import imageio.v2 as imageio

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._shape = shape
        self._writer = imageio.get_writer(
            self.path, fps=self.fps, codec="libx264", quality=7, macro_block_size=2,
            ffmpeg_log_level="error",
        )  # fmt: skip

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *_) -> None:
        self.close()


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = 10.0) -> int:
    """Write ``frames`` (``[H, W, 3]`` uint8 each) to the mp4 ``path``; returns how many."""
    with VideoWriter(path, fps) as writer:
        for frame in frames:
            writer.append(frame)
    return writer.frames
