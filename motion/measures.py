"""How well a motion generator follows a plan, and how its feet behave: ``egoseek bench motion``.

- **tracking**: position and heading error at the end of a plan;
- **sway**: the farthest the root strays from the plan's path (the polyline through its
  positions) over the whole motion; a plan free for ``footprint + sway`` keeps the body free;
- **foot skating**: the mean horizontal speed (cm/s) of the contact joints (``foot_names``)
  while they are on the floor, over frames whose both ends are in contact.
"""

from __future__ import annotations

import math
import time

import numpy as np

from egoseek.sim.agent import wrap_angle

from .base import FRAME_DT, STEP_DT, MotionGenerator, PlanPath

STEPS = 24  # every bench plan is followed for 24 steps (3.6 s)


def bench_plans() -> dict[str, np.ndarray]:
    """The plans of ``egoseek bench motion``, 25 rows each (24 steps), all starting at rest at
    the origin facing +x: a line at 0.8 m/s, a turn on the spot (1 rad/s to 90 deg), an arc
    (r = 2 m at 0.8 m/s), a side-step to the left at 0.66 m/s and a back-step at 0.66 m/s (the
    abstract agent's largest side-step and a third of its back-step, 0.1 m a step)."""
    t = np.arange(STEPS + 1) * STEP_DT
    plans = {name: np.zeros((STEPS + 1, 6)) for name in ("line", "turn", "arc", "side", "back")}
    plans["line"][:, 0] = 0.8 * t
    plans["turn"][:, 2] = np.minimum(1.0 * t, math.pi / 2)
    arc = plans["arc"]
    arc[:, 0], arc[:, 1], arc[:, 2] = 2 * np.sin(0.4 * t), 2 * (1 - np.cos(0.4 * t)), 0.4 * t
    plans["side"][:, 1] = 0.66 * t
    plans["back"][:, 0] = -0.66 * t
    return plans


def path_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance ``[N]`` from ``points [N, 2]`` to the polyline through ``path [K, 2]``."""
    a, b = path[:-1], path[1:]
    d = b - a
    length2 = np.maximum((d * d).sum(axis=1), 1e-12)
    s = np.clip(((points[:, None, :] - a) * d).sum(axis=2) / length2, 0.0, 1.0)
    nearest = a + s[..., None] * d
    return np.linalg.norm(points[:, None, :] - nearest, axis=2).min(axis=1)


def sway(frames_roots: np.ndarray, plan: np.ndarray) -> float:
    """The farthest (m) the roots of every frame are from the plan's path, sampled densely."""
    path = PlanPath(plan)
    dense = path.at(np.arange(0.0, path.duration + 1e-9, FRAME_DT))[:, :2]
    return float(path_distance(np.asarray(frames_roots)[:, :2], dense).max())


def foot_skating(frames_joints: np.ndarray, frames_contacts: np.ndarray, feet: list[int]) -> float:
    """Mean horizontal speed (cm/s) of joints ``feet`` over frames they are in contact at both
    ends of; NaN when no foot ever is."""
    xy = np.asarray(frames_joints)[:, feet, :2]
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=2) / FRAME_DT * 100.0
    on = np.asarray(frames_contacts) > 0
    held = on[1:] & on[:-1]
    return float(speed[held].mean()) if held.any() else float("nan")


def follow(generator: MotionGenerator, plan: np.ndarray):
    """Follow ``plan`` from rest at its start for all its steps; returns (chunk, seconds)."""
    generator.reset(plan[0])
    start = time.perf_counter()
    chunk = generator.generate(plan, len(plan) - 1, dense=True)
    return chunk, time.perf_counter() - start


def measure(generator: MotionGenerator, repeats: int = 1) -> dict[str, float]:
    """Every bench plan once (timed ``repeats`` times): end errors per plan, the largest sway,
    foot skating over all plans, and milliseconds per abstract step (median)."""
    feet = [generator.joint_names.index(n) for n in generator.foot_names]
    row: dict[str, float] = {}
    times, skating, weights, sways = [], [], [], []
    for name, plan in bench_plans().items():
        for _ in range(max(repeats, 1)):
            chunk, seconds = follow(generator, plan)
            times.append(seconds / (len(plan) - 1))
        row[f"{name}_position_error_m"] = float(np.linalg.norm(chunk.roots[-1, :2] - plan[-1, :2]))
        row[f"{name}_yaw_error_rad"] = float(abs(wrap_angle(chunk.roots[-1, 2] - plan[-1, 2])))
        sways.append(sway(chunk.frames_roots, plan))
        on = np.asarray(chunk.frames_contacts) > 0
        held = int((on[1:] & on[:-1]).sum())
        if held:
            skating.append(foot_skating(chunk.frames_joints, chunk.frames_contacts, feet))
            weights.append(held)
    row["sway_m"] = float(max(sways))
    row["skating_cm_s"] = float(np.average(skating, weights=weights)) if weights else float("nan")
    row["ms_per_step"] = 1000 * float(np.median(times))
    return row
