"""The motion generators track plans, and each keeps its own physical promise:
fetch never moves sideways, the biped's stance feet never slide, PFNN walks with alternating feet.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from egoseek.motion import make_generator
from egoseek.motion.base import FRAMES_PER_STEP, STEP_DT, check_plan
from egoseek.motion.pfnn import PFNNWeightsError, load_weights
from egoseek.sim.agent import wrap_angle

PFNN_DIR = Path(__file__).resolve().parents[2] / "shared" / "pfnn" / "network"
needs_pfnn = pytest.mark.skipif(
    not PFNN_DIR.is_dir(),
    reason=f"PFNN weights not found at {PFNN_DIR} (non-commercial licence: not shipped)",
)

# position / yaw tolerances after following a plan (m, rad): the procedural generators follow
# within their limits exactly; PFNN is a learned controller that sways and lags a little.
TOLERANCE = {"fetch": (0.02, 0.02), "biped": (0.02, 0.02), "pfnn": (0.30, 0.15)}


def make(name: str):
    if name == "pfnn":
        if not PFNN_DIR.is_dir():
            pytest.skip(f"PFNN weights not found at {PFNN_DIR}")
        return make_generator("pfnn", pfnn_weights=PFNN_DIR)
    return make_generator(name)


def line_plan(speed: float, steps: int, lateral: float = 0.0) -> np.ndarray:
    """Walk along +x at ``speed`` (m/s) and sideways at ``lateral`` (m/s), facing +x."""
    k = np.arange(steps + 1)
    states = np.zeros((steps + 1, 6))
    states[:, 0] = speed * STEP_DT * k
    states[:, 1] = lateral * STEP_DT * k
    states[:, 3] = 1.5
    return states


def turn_plan(rate: float, angle: float, steps: int) -> np.ndarray:
    """Turn on the spot at ``rate`` (rad/s) up to ``angle``, then hold."""
    states = np.zeros((steps + 1, 6))
    states[:, 2] = np.minimum(rate * STEP_DT * np.arange(steps + 1), angle)
    return states


def arc_plan(radius: float, speed: float, steps: int) -> np.ndarray:
    """Walk a circle of ``radius`` to the left at ``speed``, facing along it."""
    t = np.arange(steps + 1) * STEP_DT
    w = speed / radius
    states = np.zeros((steps + 1, 6))
    states[:, 0] = radius * np.sin(w * t)
    states[:, 1] = radius * (1 - np.cos(w * t))
    states[:, 2] = w * t
    return states


def follow(gen, plan: np.ndarray, M: int, dense: bool = False):
    gen.reset(plan[0])
    return gen.generate(plan, M, dense=dense)


@pytest.mark.parametrize("name", ["fetch", "biped", "pfnn"])
def test_tracks_a_straight_line(name):
    gen = make(name)
    plan = line_plan(0.8, 30)
    chunk = follow(gen, plan, 24, dense=True)
    pos_tol, yaw_tol = TOLERANCE[name]
    assert chunk.roots.shape == (24, 4) and chunk.head.shape == (24, 2)
    # a contact per foot_names point (pfnn: four), every step and every frame
    assert chunk.contacts.shape == (24, len(gen.foot_names))
    assert chunk.frames_contacts.shape == (24 * 9, len(gen.foot_names))
    assert chunk.joints.shape == (24, len(gen.joint_names), 3)
    assert len(gen.parents) == len(gen.joint_names)
    error = np.linalg.norm(chunk.roots[-1, :2] - plan[24, :2])
    assert error < pos_tol, f"{name} ended {error:.3f} m from the plan"
    assert abs(wrap_angle(chunk.roots[-1, 2])) < yaw_tol
    assert np.all(chunk.roots[:, 3] > 0.9)  # a camera, somewhere near head height


@pytest.mark.parametrize("name", ["fetch", "biped", "pfnn"])
def test_tracks_a_turn_on_the_spot(name):
    gen = make(name)
    chunk = follow(gen, turn_plan(1.0, math.pi / 2, 24), 24)
    pos_tol, yaw_tol = TOLERANCE[name]
    assert abs(wrap_angle(chunk.roots[-1, 2] - math.pi / 2)) < yaw_tol
    assert np.linalg.norm(chunk.roots[-1, :2]) < pos_tol


@pytest.mark.parametrize("name", ["fetch", "biped", "pfnn"])
def test_tracks_an_arc(name):
    gen = make(name)
    plan = arc_plan(2.0, 0.8, 30)
    chunk = follow(gen, plan, 24)
    pos_tol, yaw_tol = TOLERANCE[name]
    assert np.linalg.norm(chunk.roots[-1, :2] - plan[24, :2]) < pos_tol
    assert abs(wrap_angle(chunk.roots[-1, 2] - plan[24, 2])) < yaw_tol


def lateral_motion(frames_roots: np.ndarray) -> np.ndarray:
    """Sideways displacement per frame in the body's own frame (mean heading of the frame)."""
    d = np.diff(frames_roots[:, :2], axis=0)
    heading = frames_roots[:-1, 2] + wrap_angle(np.diff(frames_roots[:, 2])) / 2
    return -np.sin(heading) * d[:, 0] + np.cos(heading) * d[:, 1]


@pytest.mark.parametrize("mode", ["direct", "pursuit"])
def test_fetch_never_moves_sideways(mode):
    gen = make_generator("fetch", mode=mode)
    plans = [line_plan(0.8, 20, lateral=0.5), arc_plan(1.0, 0.9, 20), turn_plan(1.0, 3.0, 20)]
    for plan in plans:
        chunk = follow(gen, plan, 20, dense=True)
        moved = np.abs(np.diff(chunk.frames_roots[:, :2], axis=0)).max()
        assert moved > 0 or plan is plans[2]
        assert np.abs(lateral_motion(chunk.frames_roots)).max() < 1e-9
        speed = np.linalg.norm(np.diff(chunk.frames_roots[:, :2], axis=0), axis=1) * 60
        turn = np.abs(wrap_angle(np.diff(chunk.frames_roots[:, 2]))) * 60
        assert speed.max() <= gen.config.max_speed + 1e-9
        assert turn.max() <= gen.config.max_turn_rate + 1e-9


def test_fetch_direct_drops_the_sideways_part_of_the_plan():
    gen = make_generator("fetch")  # direct: the paper's "actions applied directly"
    chunk = follow(gen, line_plan(0.0, 10, lateral=0.6), 10)
    assert np.allclose(chunk.roots[:, :3], 0.0)  # a pure side-step cannot be executed at all
    chunk = follow(gen, line_plan(0.6, 10, lateral=0.6), 10)
    assert np.allclose(chunk.roots[-1, :2], [0.9, 0.0])  # the forward part is
    assert np.allclose(chunk.roots[:, 3], 1.05)  # the telescoping torso's camera height


def test_fetch_respects_its_limits_on_a_fast_plan():
    gen = make_generator("fetch")
    chunk = follow(gen, line_plan(2.0, 10), 10)
    assert chunk.roots[-1, 0] == pytest.approx(1.0 * 10 * STEP_DT)  # 1 m/s, not 2
    head_plan = line_plan(0.0, 4)
    head_plan[:, 4], head_plan[:, 5] = 1.2, -2.5
    chunk = follow(gen, head_plan, 4)
    assert np.all(chunk.head[:, 0] <= 0.76) and np.all(chunk.head[:, 1] >= -1.57)


def biped_walk(gen, pieces) -> tuple[np.ndarray, np.ndarray]:
    """Run ``pieces`` of (plan maker, steps) back to back, each starting where the body is.
    Returns per-frame ankle positions [N, 2, 3] and contacts [N, 2]."""
    gen.reset(np.zeros(6))
    ankles, contacts = [], []
    ia = [gen.joint_names.index(n) for n in gen.foot_names]
    for make_plan, steps in pieces:
        x, y, yaw, _ = gen.root
        local = make_plan(steps)
        c, s = math.cos(yaw), math.sin(yaw)
        plan = local.copy()
        plan[:, 0] = x + c * local[:, 0] - s * local[:, 1]
        plan[:, 1] = y + s * local[:, 0] + c * local[:, 1]
        plan[:, 2] = yaw + local[:, 2]
        chunk = gen.generate(plan, steps, dense=True)
        ankles.append(chunk.frames_joints[:, ia])
        contacts.append(chunk.frames_contacts)
    return np.concatenate(ankles), np.concatenate(contacts)


def test_biped_stance_feet_do_not_slide():
    gen = make_generator("biped")
    pieces = [
        (lambda n: line_plan(1.0, n), 12),
        (lambda n: arc_plan(1.0, 0.7, n), 12),
        (lambda n: turn_plan(2.0, 2.5, n), 10),
        (lambda n: line_plan(-0.5, n), 10),  # backward steps
        (lambda n: line_plan(0.0, n, lateral=0.5), 10),  # side-steps
        (lambda n: line_plan(0.0, n), 8),  # stop
    ]
    ankles, contacts = biped_walk(gen, pieces)
    held = (contacts[1:] > 0) & (contacts[:-1] > 0)  # in contact over the whole frame
    moved = np.linalg.norm(np.diff(ankles, axis=0), axis=2)
    assert held.sum() > 0.5 * held.size
    assert moved[held].max() < 1e-6, "a foot slid while in contact with the floor"
    assert np.all(ankles[contacts > 0][:, 2] < 0.07)  # planted feet are on the floor
    swings = np.diff(contacts, axis=0) < 0  # lift-offs
    assert swings[:, 0].sum() >= 5 and swings[:, 1].sum() >= 5
    assert np.all(contacts[-30:] == 1)  # standing at the end: both feet down


def alternate(events: list[np.ndarray]) -> bool:
    """True when the left and right feet's event frames interleave: L R L R ..."""
    order = sorted([(f, 0) for f in events[0]] + [(f, 1) for f in events[1]])
    feet = np.array([foot for _, foot in order])
    return bool(np.all(feet[1:] != feet[:-1]))


def test_biped_walks_with_alternating_steps_and_a_bobbing_camera():
    gen = make_generator("biped")
    chunk = follow(gen, line_plan(1.2, 30), 30, dense=True)
    left, right = chunk.frames_contacts.T
    assert np.all((left > 0) | (right > 0))  # walking: never both feet in the air
    lifts = [np.flatnonzero(np.diff(c) < 0) for c in (left, right)]
    assert alternate(lifts), "feet did not alternate"
    height = chunk.frames_roots[60:, 3]
    assert 1.40 < height.min() and height.max() < 1.60
    assert height.max() - height.min() > 0.01


@needs_pfnn
def test_pfnn_walks_forward_with_a_periodic_alternating_gait():
    gen = make("pfnn")
    chunk = follow(gen, line_plan(1.0, 40), 40, dense=True)
    assert chunk.contacts.shape == (40, len(gen.foot_names)) == (40, 4)  # heel, toe per leg
    heel_toe = chunk.frames_contacts[60:].astype(int)  # after the first second
    left, right = heel_toe[:, 0] | heel_toe[:, 1], heel_toe[:, 2] | heel_toe[:, 3]
    touchdowns = [np.flatnonzero(np.diff(c) > 0) for c in (left, right)]
    assert len(touchdowns[0]) >= 3 and len(touchdowns[1]) >= 3
    assert alternate(touchdowns), "feet did not alternate"
    periods = np.diff(touchdowns[0]) / 60.0
    assert 0.7 < periods.mean() < 1.6 and periods.std() < 0.15  # a steady walking cycle
    speed = np.linalg.norm(chunk.frames_roots[-1, :2] - chunk.frames_roots[60, :2]) / (
        (len(chunk.frames_roots) - 61) / 60
    )
    assert 0.8 < speed < 1.2


@needs_pfnn
def test_pfnn_weights_load_with_the_documented_shapes():
    w = load_weights(PFNN_DIR)
    assert w.W0.shape == (50, 512, 342) and w.W1.shape == (50, 512, 512)
    assert w.W2.shape == (50, 311, 512) and w.b2.shape == (50, 311)
    assert w.parents[0] == -1 and len(w.parents) == 31
    y = w.forward(w.Xmean.copy(), 0.0)
    assert y.shape == (311,) and np.all(np.isfinite(y))


def test_pfnn_weights_errors_name_the_problem(tmp_path):
    with pytest.raises(PFNNWeightsError, match="not a directory"):
        load_weights(tmp_path / "nowhere")
    with pytest.raises(ValueError, match="--pfnn-weights"):
        make_generator("pfnn")


def test_bad_plans_and_names_are_refused():
    with pytest.raises(ValueError, match="unknown motion generator 'robot'"):
        make_generator("robot")
    with pytest.raises(ValueError, match=r"states\[T\+1, 6\]"):
        check_plan(np.zeros((5, 4)), 1)
    with pytest.raises(ValueError, match="M must be in"):
        check_plan(np.zeros((5, 6)), 5)
    with pytest.raises(ValueError, match="NaN"):
        check_plan(np.full((5, 6), np.nan), 1)
    assert FRAMES_PER_STEP == 9


@pytest.mark.parametrize("name", ["fetch", "biped", "pfnn"])
def test_nominal_body_facts_match_the_loaded_generator(name):
    """The graph's body facts without loading weights (motion.graph.nominal) are the generator's."""
    from egoseek.motion.graph import nominal

    gen = make(name)
    radius, height, holonomic, margin = nominal(name)
    assert radius == gen.body_radius
    assert holonomic == gen.holonomic
    assert margin == gen.plan_margin
    assert height == pytest.approx(gen.camera_height, abs=0.01)
