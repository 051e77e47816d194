"""Algorithm 1's bookkeeping, the 1-step baseline and the footprint check.

The first tests use a small world written here whose camera encodes the state it was rendered
at in the depth image, so each frame in the history can be traced to the state it came from.
The last runs the real scene, renderer and abstract agent.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from egoseek.motion import Replanner, ReplannerConfig, make_generator
from egoseek.motion.replanner import abstract_step, extrapolate
from egoseek.sim.mask_features import mask_features

SCALE = np.array([0.2, 0.1, 0.5, 0.25, 0.25])  # the abstract agent's max_step


class StateCamera:
    """Renders a 8x8 'depth' whose first row holds the state; the mask is on when x > 1."""

    def __init__(self):
        self.calls = 0

    def __call__(self, state):
        self.calls += 1
        depth = np.zeros((8, 8), np.float32)
        depth[0, :6] = state
        mask = np.zeros((8, 8), np.uint8)
        mask[2:4, 2:4] = state[0] > 1.0
        return depth, mask


class SweepPolicy:
    """Walks forward-left while sweeping the head back and forth (depends on the observation)."""

    def __init__(self):
        self.seen = []

    def __call__(self, obs, state):
        self.seen.append((obs["depth"].copy(), np.asarray(state).copy()))
        return sweep_action(float(obs["head"][1]))


def sweep_action(pan):
    return np.array([0.8, 0.6, 0.2, 0.1, 1.0 if pan < 0.5 else -1.0])


def kinematic_step(state, action):
    """The abstract agent without obstacles: body-frame moves of ``action * SCALE``."""
    d = np.clip(action, -1, 1) * SCALE
    x, y, yaw, h, tilt, pan = state
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            x + c * d[0] - s * d[1],
            y + s * d[0] + c * d[1],
            yaw + d[2],
            h,
            np.clip(tilt + d[3], -1.0, 0.6),
            np.clip(pan + d[4], -1.4, 1.4),
        ]
    )


def decode(depth):
    return depth[0, :6].astype(np.float64)


def straight_ahead(obs, state):
    """Forward, head sweeping: into whatever is in front."""
    return np.array([1.0, 0.0, 0.0, 0.0, 1.0 if obs["head"][1] < 0.5 else -1.0])


def build(M=3, T=8, method="ours", generator="fetch", clearance=None, policy=None, **config):
    camera, policy = StateCamera(), policy or SweepPolicy()
    cfg = ReplannerConfig(T=T, M=M, method=method, **config)
    replanner = Replanner(
        camera, policy, kinematic_step, make_generator(generator), cfg, clearance, mask_features
    )
    return replanner, camera, policy


START = np.array([0.0, 0.0, 0.3, 1.05, 0.0, 0.0])


def test_one_cycle_is_algorithm_1():
    replanner, camera, policy = build(M=3, T=8)
    obs = replanner.reset(START)
    assert all(np.allclose(decode(f), START) for f in obs["depth"])  # history = first frame x5
    camera.calls, policy.seen = 0, []
    cycle = replanner.cycle()

    # lines 2-7: T policy queries on imagined observations, T renders, one plan
    assert cycle.plan.shape == (9, 6) and np.allclose(cycle.plan[0], START)
    assert replanner.attempts == 1
    for t in range(1, 9):
        assert np.allclose(cycle.plan[t], kinematic_step(cycle.plan[t - 1], cycle.actions[t - 1]))
    imagined = [decode(depth[0]) for depth, _ in policy.seen[1:8]]
    assert np.allclose(imagined, cycle.plan[1:8])  # the rollout saw its own imagined frames

    # line 8: M poses executed; fetch cannot side-step, so it deviates from the plan
    assert cycle.executed == 3 and len(cycle.states) == 4
    assert np.linalg.norm(cycle.plan[3, :2] - cycle.states[3, :2]) > 0.05

    # lines 10-11: the regenerated states take root and camera height from the poses
    assert np.allclose(cycle.states[1:, :3], cycle.chunk.roots[:, :3])
    assert np.allclose(cycle.states[1:, 3], cycle.chunk.roots[:, 3])

    # lines 12-16: the policy is queried on the regenerated observations, and its head
    # command overwrites the pose's head
    regenerated = policy.seen[8:]
    assert len(regenerated) == 3
    for i, (depth, state) in enumerate(regenerated):
        assert np.allclose(decode(depth[0]), cycle.states[i]) and np.allclose(
            state, cycle.states[i]
        )  # o_i from the executed pose
        action = sweep_action(cycle.states[i, 5])  # the obs's head is s_i's
        expected_head = kinematic_step(cycle.states[i], action)[4:6]
        assert np.allclose(cycle.chunk.head[i], expected_head)
        assert np.allclose(cycle.states[i + 1, 4:6], expected_head)

    # line 13: the real history holds the regenerated frames, newest first, no imagined ones
    history = [decode(f) for f in replanner.history.frames]
    assert np.allclose(history[:4], cycle.states[::-1])
    assert np.allclose(history[4], START)
    assert cycle.policy_queries == 8 + 3 and cycle.renders == 3
    assert camera.calls == 8 + 3  # each executed step rendered once (line 17 is the last)
    assert np.allclose(replanner.state, cycle.states[-1])


@pytest.mark.parametrize("M", [1, 3, 5])
def test_replans_every_M_steps_from_where_the_body_is(M):
    replanner, _, _ = build(M=M, T=10, generator="biped")
    replanner.reset(START)
    cycles = [replanner.cycle() for _ in range(4)]
    assert replanner.attempts == 4
    assert [c.executed for c in cycles] == [M] * 4
    for before, after in zip(cycles, cycles[1:], strict=False):
        assert np.allclose(after.plan[0], before.states[-1])  # each plan starts at the pose
        assert np.allclose(before.states[-1, :3], after.chunk.roots[0, :3], atol=0.5)
    assert np.allclose(replanner.generator.root[:3], cycles[-1].states[-1, :3])


def test_one_step_baseline_queries_once_and_follows_a_straight_line():
    replanner, camera, policy = build(M=1, T=1, method="1-step", one_step_horizon=6)
    replanner.reset(START)
    policy.seen = []
    cycle = replanner.cycle()
    assert len(policy.seen) == 1 and cycle.policy_queries == 1 and replanner.attempts == 1
    plan = cycle.plan
    assert plan.shape == (7, 6)
    steps = np.diff(plan[:, :2], axis=0)
    assert np.allclose(steps, steps[0])  # a straight line, constant steps
    assert np.allclose(np.diff(plan[:, 2]), 0.2 * 0.5)  # turning at the action's rate
    assert cycle.executed == 6 and cycle.renders == 6
    assert np.allclose(cycle.chunk.head, plan[1:, 4:6])  # no re-query: the head follows the line
    history = [decode(f) for f in replanner.history.frames]
    assert np.allclose(history[:5], cycle.states[::-1][:5])


def test_extrapolation_clips_the_head():
    cfg = ReplannerConfig()
    plan = extrapolate(START, np.array([1, 0, 0, 1, 1]), 10, cfg)
    assert plan[-1, 4] == pytest.approx(0.6) and plan[-1, 5] == pytest.approx(1.4)
    assert plan[-1, 0] == pytest.approx(10 * 0.2 * math.cos(0.3))


def wall_clearance(xy):
    """A wall along x = 1.5: distance to it."""
    return 1.5 - np.asarray(xy)[:, 0]


@pytest.mark.parametrize("generator", ["fetch", "biped"])
def test_poses_that_would_penetrate_are_cut_and_the_body_holds(generator):
    replanner, _, _ = build(
        M=5, T=10, generator=generator, clearance=wall_clearance, policy=straight_ahead
    )
    replanner.reset(np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]))
    radius = replanner.generator.body_radius
    cycles = [replanner.cycle() for _ in range(12)]
    roots = np.concatenate([c.chunk.roots for c in cycles])
    assert wall_clearance(roots[:, :2]).min() >= radius  # never into the wall
    assert replanner.penetrations >= 1 and any(c.penetrated for c in cycles)
    assert replanner.holds >= 1  # pressed against the wall, it eventually only turns its head
    assert roots[:, 0].max() > 1.5 - radius - 0.3  # but it did get close


@pytest.mark.parametrize("stuck_cycles", [0, 3])
def test_a_body_held_at_a_wall_tells_the_policy_it_is_blocked(stuck_cycles):
    """The replanner's bumper: after ``stuck_cycles`` cycles that asked to move and did not,
    the next real observation of each cycle says ``blocked``; a moving body never does."""
    seen = []

    def recording(obs, state):
        seen.append(bool(obs.get("blocked", False)))
        return straight_ahead(obs, state)

    replanner, _, _ = build(M=1, T=3, clearance=wall_clearance, policy=recording,
                            stuck_cycles=stuck_cycles)  # fmt: skip
    replanner.reset(np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]))
    still_before = []
    for _ in range(20):
        still_before.append(replanner.still_cycles)
        seen.clear()
        replanner.cycle()
        assert seen.count(True) == (0 < stuck_cycles <= still_before[-1])  # once, when stuck
    assert max(still_before) >= 5  # it did press against the wall for a while
    assert replanner.bumps == (sum(0 < stuck_cycles <= n for n in still_before))
    if stuck_cycles:
        assert replanner.bumps >= 1
    with pytest.raises(ValueError, match="stuck_cycles"):
        ReplannerConfig(stuck_cycles=-1)


def test_dense_frames_are_checked_between_the_steps():
    replanner, _, _ = build(
        M=5, T=10, generator="biped", clearance=wall_clearance, policy=straight_ahead
    )
    replanner.dense = True
    replanner.reset(np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0]))
    for _ in range(12):
        cycle = replanner.cycle()
        assert wall_clearance(cycle.chunk.frames_roots[:, :2]).min() >= 0.25
        assert len(cycle.chunk.frames_roots) == 9 * cycle.executed
    assert replanner.penetrations >= 1


def test_config_is_checked():
    with pytest.raises(ValueError, match="M <= T"):
        ReplannerConfig(T=3, M=5)
    with pytest.raises(ValueError, match="method"):
        ReplannerConfig(method="2-step")
    replanner, _, _ = build()
    with pytest.raises(RuntimeError, match="reset"):
        replanner.cycle()


def test_real_scene_renderer_and_agent():
    """Algorithm 1 in a procedural home with the Embree camera and the abstract agent."""
    from egoseek.sim.agent import AbstractAgent, AgentConfig
    from egoseek.sim.task import SearchEnv

    env = SearchEnv(scene=3, seed=0, randomize_height=False, height_noise=0.0)
    _, info = env.reset(seed=0)
    gen = make_generator("biped")
    agent = AbstractAgent(env.scene.free_space, AgentConfig(body_radius=gen.body_radius))
    policy = SweepPolicy()
    replanner = Replanner(
        env.render_state,
        policy,
        abstract_step(agent),
        gen,
        ReplannerConfig(T=6, M=3),
        clearance=env.scene.free_space.clearance,
    )
    replanner.reset(info["state"])
    for _ in range(5):
        cycle = replanner.cycle()
        clearance = env.scene.free_space.clearance(cycle.chunk.roots[:, :2])
        assert np.all(clearance >= gen.body_radius)
        plan_clearance = env.scene.free_space.clearance(cycle.plan[:, :2])
        assert np.all(
            plan_clearance > agent.config.body_radius
        )  # the abstract plan is collision-free
        depth, _ = env.render_state(cycle.states[-1])
        assert np.array_equal(replanner.history.frames[0], depth)  # o_M at the executed pose
        assert 0.0 <= depth.min() and depth.max() <= 1.0
    assert replanner.attempts == 5


def test_a_policy_with_memory_can_imagine_with_a_copy():
    """With ``imagination``, lines 3-7 use a copy: the acting policy sees only real frames."""
    import copy

    acting = SweepPolicy()
    copies = []

    def imagination():
        copies.append(copy.deepcopy(acting))
        return copies[-1]

    cfg = ReplannerConfig(T=6, M=2)
    replanner = Replanner(
        StateCamera(), acting, kinematic_step, make_generator("biped"), cfg, None, mask_features,
        imagination=imagination,
    )  # fmt: skip
    replanner.reset(START)
    for _ in range(3):
        cycle = replanner.cycle()
    assert len(copies) == 3 and all(len(c.seen) >= 6 for c in copies)
    assert len(acting.seen) == 3 * 2  # only the regeneration queries (line 14)
    for depth, state in acting.seen:  # and every one of them on a rendered real pose
        assert np.allclose(decode(depth[0]), state)
    assert cycle.policy_queries == 6 + 2


class OpenFloor:
    """A free space with nothing in it (what sim.agent needs of one)."""

    resolution = 0.02

    def clearance(self, xy):
        return np.full(len(np.atleast_2d(xy)), 10.0)


@pytest.mark.parametrize("sidesteps", [True, False])
def test_plans_for_a_character_that_cannot_side_step_do_not(sidesteps):
    from egoseek.sim.agent import AbstractAgent

    step = abstract_step(AbstractAgent(OpenFloor()), sidesteps=sidesteps)
    cfg = ReplannerConfig(T=6, M=3)
    gen = make_generator("fetch")
    assert gen.holonomic is False and make_generator("biped").holonomic is True
    replanner = Replanner(StateCamera(), SweepPolicy(), step, gen, cfg, None, mask_features)
    replanner.reset(START)
    plan = replanner.cycle().plan  # the sweep policy always asks for dy = 0.6
    d = np.diff(plan[:, :2], axis=0)
    yaw = plan[:-1, 2]
    lateral = -np.sin(yaw) * d[:, 0] + np.cos(yaw) * d[:, 1]
    if sidesteps:
        assert np.allclose(lateral, 0.6 * 0.1)
    else:
        assert np.allclose(lateral, 0.0, atol=1e-12)


def test_a_pose_closer_to_furniture_than_the_plans_clearance_can_plan_its_way_out(tmp_path):
    """A start drawn for the 0.25 m body, or a character's sway, leaves the body nearer a wall
    than its plans keep (pfnn: 0.311 m): from there it may move anywhere no deeper."""
    import trimesh

    from egoseek.sim import AbstractAgent, AgentConfig, load_scene

    floor = trimesh.creation.box(extents=[8.0, 4.0, 0.02])
    floor.apply_translation([2.0, 0.0, -0.01])
    wall = trimesh.creation.box(extents=[0.6, 3.0, 0.8])  # its face at x = 1.7
    wall.apply_translation([2.0, 0.0, 0.4])
    trimesh.util.concatenate([floor, wall]).export(tmp_path / "wall.ply")
    scene = load_scene(tmp_path / "wall.ply")
    step = abstract_step(AbstractAgent(scene.free_space, AgentConfig(body_radius=0.311)))
    inside = np.array([1.7 - 0.29, 0.0, 0.0, 1.5, 0.0, 0.0])  # facing the wall, 0.29 m away
    assert scene.free_space.clearance(inside[None, :2])[0] < 0.311
    away = step(inside, np.array([-1.0, 0.0, 0.0, 0.0, 0.0]))  # a back-step
    along = step(inside, np.array([0.0, 1.0, 0.0, 0.0, 0.0]))  # a side-step along the wall
    into = step(inside, np.array([1.0, 0.0, 0.0, 0.0, 0.0]))
    assert away[0] < inside[0] - 0.05 and along[1] > 0.05
    assert into[0] <= inside[0] + 1e-6  # never deeper
