"""Scan matching: correct a noisy odometry pose by fitting the new frame to the map so far.

Dead reckoning drifts (``sim.body_sense.Odometry``: a few cm and a degree a step add up to
decimetres and tens of degrees over an episode), and a map built on it smears: walls double,
doorways close. Each new frame's obstacle points are compared with the obstacles already mapped
(correlative scan matching, as 2-D lidar SLAM does it): the poses in a small window around the
odometry's prediction are scored by how well the points fall on mapped obstacles (a Gaussian
likelihood field of the distance to the nearest one), less a prior that prefers the prediction,
and the best one is taken. The searcher's map then integrates the frame at that pose.

Arrays in, arrays out: ``likelihood_field`` on an obstacle grid, ``match`` on the field and the
frame's points in the body frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage


@dataclass(frozen=True)
class MatchConfig:
    """The search window and its scoring (metres, radians)."""

    sigma: float = 0.1
    """Width of the likelihood field around each mapped obstacle."""
    yaw_window: float = 0.06
    """Corrections searched: yaw in +- this, in steps of ``yaw_step``."""
    yaw_step: float = 0.015
    xy_window: float = 0.1
    """Corrections searched: x and y in +- this, in steps of ``xy_step``."""
    xy_step: float = 0.025
    prior_xy: float = 0.04
    """How far a correction is believed likely (the odometry's few-step error)."""
    prior_yaw: float = 0.04
    prior_weight: float = 0.02
    """Score lost per unit of the squared, prior-scaled correction."""
    min_points: int = 40
    """Fewer obstacle points than this in a frame (facing open floor): keep the prediction."""
    min_mapped: int = 60
    """Fewer mapped obstacle cells than this (the first frames): keep the prediction."""
    crop: float = 6.0
    """Half side (m) of the map crop the field is computed on, around the predicted pose."""


def likelihood_field(obstacle: np.ndarray, cell: float, sigma: float) -> np.ndarray:
    """``exp(-d^2 / 2 sigma^2)`` with ``d`` the distance (m) from each cell to the nearest
    ``obstacle`` cell: 1 on an obstacle, falling to 0 a few ``sigma`` away."""
    distance = ndimage.distance_transform_edt(~obstacle) * cell
    return np.exp(-0.5 * (distance / sigma) ** 2).astype(np.float32)


def candidates(config: MatchConfig, scale: int = 1) -> np.ndarray:
    """``[K, 3]`` corrections ``(dx, dy, dyaw)`` in the window at ``scale`` times the steps,
    the zero correction first."""
    yaw_step, xy_step = config.yaw_step * scale, config.xy_step * scale
    yaw = np.arange(-config.yaw_window, config.yaw_window + 1e-9, yaw_step)
    xy = np.arange(-config.xy_window, config.xy_window + 1e-9, xy_step)
    grid = np.stack(np.meshgrid(xy, xy, yaw, indexing="ij"), -1).reshape(-1, 3)
    order = np.argsort(np.abs(grid).sum(1), kind="stable")
    return grid[order]


def score(field: np.ndarray, origin: np.ndarray, cell: float, points: np.ndarray,
          pose: np.ndarray, corrections: np.ndarray, config: MatchConfig) -> np.ndarray:  # fmt: skip
    """The score of each correction: the mean field value under the moved points, less the
    prior's penalty."""
    yaw = pose[2] + corrections[:, 2]
    c, s = np.cos(yaw), np.sin(yaw)
    px, py = points[:, 0][None], points[:, 1][None]
    wx = pose[0] + corrections[:, 0:1] + c[:, None] * px - s[:, None] * py
    wy = pose[1] + corrections[:, 1:2] + s[:, None] * px + c[:, None] * py
    cols = np.floor((wx - origin[0]) / cell).astype(np.int64)
    rows = np.floor((wy - origin[1]) / cell).astype(np.int64)
    inside = (rows >= 0) & (rows < field.shape[0]) & (cols >= 0) & (cols < field.shape[1])
    values = np.where(inside, field[np.clip(rows, 0, field.shape[0] - 1),
                                    np.clip(cols, 0, field.shape[1] - 1)], 0.0)  # fmt: skip
    prior = (corrections[:, 0] ** 2 + corrections[:, 1] ** 2) / config.prior_xy**2
    prior += corrections[:, 2] ** 2 / config.prior_yaw**2
    return values.mean(1) - config.prior_weight * prior


def match(field: np.ndarray, origin: np.ndarray, cell: float, points: np.ndarray,
          pose: np.ndarray, config: MatchConfig = MatchConfig()) -> tuple[np.ndarray, float]:  # fmt: skip
    """The pose ``[x, y, yaw]`` near ``pose`` at which body-frame ``points`` ``[N, 2]`` best fit
    ``field`` (cells of ``cell`` metres, cell ``(0, 0)`` at world ``origin``; row = y, col =
    x), and its score gain over ``pose``'s own. Coarse to fine: the window at twice the steps,
    then the steps around the best of those (a sixth of the full search's work)."""
    coarse = candidates(config, scale=2)
    scores = score(field, origin, cell, points, pose, coarse, config)
    best = coarse[int(np.argmax(scores))]
    around = np.stack(np.meshgrid(*[np.array([-1.0, 0.0, 1.0]) * step for step in
                                    (config.xy_step, config.xy_step, config.yaw_step)],
                                  indexing="ij"), -1).reshape(-1, 3)  # fmt: skip
    fine = np.vstack([np.zeros((1, 3)), best + around])
    fine_scores = score(field, origin, cell, points, pose, fine, config)
    pick = int(np.argmax(fine_scores))
    corrected = np.asarray(pose, np.float64) + fine[pick]
    corrected[2] = (corrected[2] + math.pi) % (2 * math.pi) - math.pi
    return corrected, float(fine_scores[pick] - fine_scores[0])
