"""The search task: observation/action contract, reward and termination cases, randomisation,
seeding. Real rendering and real free space on a room the tests build from boxes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from shapely.geometry import Point
from shapely.geometry import box as rect

from egoseek.sim.occupancy import FreeSpace
from egoseek.sim.scene import Room, Scene, Surface
from egoseek.sim.task import SearchEnv

W, D = 6.0, 4.0  # room size; walls around it; a table at x 4-5, y 1-2 (top at 0.75 m)


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    return mesh


@pytest.fixture(scope="module")
def room() -> Scene:
    walls = [
        _box((0, -0.1, 0), (W, 0, 2.5)),
        _box((0, D, 0), (W, D + 0.1, 2.5)),
        _box((-0.1, -0.1, 0), (0, D + 0.1, 2.5)),
        _box((W, -0.1, 0), (W + 0.1, D + 0.1, 2.5)),
    ]
    table = _box((4, 1, 0), (5, 2, 0.75))
    obstacles = [*walls, table]
    mesh = trimesh.util.concatenate([_box((0, 0, -0.05), (W, D, 0)), *obstacles])
    surfaces = [Surface(rect(4, 1, 5, 2), 0.75, "table", name="table")]
    free = FreeSpace.from_obstacles(rect(0, 0, W, D), obstacles)
    return Scene("room", None, mesh, obstacles, surfaces, free, [Room("room", rect(0, 0, W, D))])


def cube() -> trimesh.Trimesh:
    mesh = trimesh.creation.box(extents=[0.1, 0.1, 0.2])
    mesh.apply_translation([0, 0, 0.1])  # base at z = 0
    return mesh


def make_env(room, **kwargs) -> SearchEnv:
    kwargs.setdefault("target", cube())
    return SearchEnv(scene=room, **kwargs)


ON_FLOOR = [2.0, 2.0, 0.0]  # a target on the open floor
STILL = np.zeros(5, np.float32)


def test_observation_and_action_spaces_follow_the_contract(room):
    env = make_env(room, seed=0)
    obs, info = env.reset(options={"target": ON_FLOOR})
    assert set(obs) == {"depth", "mask", "head"}
    assert obs["depth"].shape == (5, 84, 84) and obs["depth"].dtype == np.float32
    assert obs["mask"].shape == (29,) and obs["mask"].dtype == np.float32
    assert obs["head"].shape == (2,) and obs["head"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (5,) and env.action_space.low.min() == -1.0
    for key in ("state", "target", "geodesic_distance", "shortest_path", "path_length",
                "collisions", "success", "visible"):  # fmt: skip
        assert key in info
    assert info["state"].shape == (6,)
    np.testing.assert_allclose(info["target"], ON_FLOOR)
    assert math.isfinite(info["shortest_path"]) and info["shortest_path"] > 0
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert isinstance(reward, float)


def test_depth_history_is_newest_first(room):
    env = make_env(room, seed=1, height_noise=0.0)
    obs, _ = env.reset(options={"target": ON_FLOOR, "start": [1.0, 1.0, 0.0]})
    assert all(np.array_equal(obs["depth"][0], obs["depth"][k]) for k in range(5))
    previous = obs["depth"][0]
    obs, *_ = env.step(np.array([0, 0, 1, 0, 0], np.float32))  # turn: a different view
    assert not np.array_equal(obs["depth"][0], previous)
    np.testing.assert_array_equal(obs["depth"][1], previous)
    depth, _ = env.render_state(env.agent.state)
    np.testing.assert_array_equal(depth, obs["depth"][0])


def look_at_floor_target(env, distance: float, facing: bool):
    """Start ``distance`` m from the floor target, facing it (or away), head tilted down."""
    yaw = math.pi if facing else 0.0
    obs, info = env.reset(options={"target": ON_FLOOR, "start": [2.0 + distance, 2.0, yaw]})
    return env.step(np.array([0, 0, 0, -1, 0], np.float32))  # tilt 0.25 rad down


def test_success_needs_distance_and_a_visible_target(room):
    env = make_env(room, seed=0, camera_height=1.05, height_noise=0.0)
    # close and visible: success, terminated, reward 10 - distance - 0.1
    obs, reward, terminated, truncated, info = look_at_floor_target(env, 0.45, facing=True)
    assert info["visible"] and obs["mask"][4:].sum() > 0
    assert info["success"] and terminated and not truncated
    assert reward == pytest.approx(10.0 - info["distance"] - 0.1)
    assert info["distance"] == pytest.approx(0.45)
    # close but facing away: no success, only the live penalty
    obs, reward, terminated, truncated, info = look_at_floor_target(env, 0.45, facing=False)
    assert not info["visible"] and not obs["mask"].any()
    assert not info["success"] and not terminated
    assert reward == pytest.approx(-0.1)
    # visible but too far: the distance penalty, no success
    obs, reward, terminated, truncated, info = look_at_floor_target(env, 1.5, facing=True)
    assert info["visible"] and not info["success"] and not terminated
    assert reward == pytest.approx(-1.5 - 0.1)


def test_timeout_after_100_steps_is_truncation(room):
    env = make_env(room, seed=0, height_noise=0.0)
    env.reset(options={"target": ON_FLOOR, "start": [5.0, 3.5, 0.0]})  # facing the wall
    for step in range(1, 101):
        _, _, terminated, truncated, info = env.step(STILL)
        assert not terminated
        assert truncated == (step == 100)
    assert info["steps"] == 100


def test_collisions_are_counted_and_penalised(room):
    env = make_env(room, seed=0, height_noise=0.0)
    env.reset(options={"target": ON_FLOOR, "start": [5.5, 3.0, 0.0]})  # 0.5 m from the wall
    forward = np.array([1, 0, 0, 0, 0], np.float32)
    rewards, counts = [], []
    for _ in range(6):
        _, reward, _, _, info = env.step(forward)
        rewards.append(reward)
        counts.append(info["collisions"])
    assert counts[-1] >= 4 and counts == sorted(counts)
    assert info["state"][0] + env.agent_config.body_radius < W  # never through the wall
    # r = -0.1 live + 0.1 * clip(-0.1 * n, -3, 0) while the target is out of sight
    for reward, n in zip(rewards, counts, strict=True):
        assert reward == pytest.approx(-0.1 + 0.1 * max(-0.1 * n, -3.0))
    assert SearchEnv.reward(False, 1.0, False, 100) == pytest.approx(-0.1 - 0.3)  # clipped


def test_seeds_reproduce_episodes(room):
    def rollout(seed):
        env = make_env(room)
        obs, info = env.reset(seed=seed, options={"target": ON_FLOOR})
        actions = np.random.default_rng(5).uniform(-1, 1, (20, 5))
        out = [info["state"]]
        for a in actions:
            obs, reward, *_, info = env.step(a)
            out.append(np.concatenate([info["state"], [reward], obs["depth"][0].ravel()]))
        return out

    a, b, c = rollout(3), rollout(3), rollout(4)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[0], c[0])


def test_height_randomisation_fixed_heights_and_noise(room):
    env = make_env(room, seed=0)
    heights = []
    for _ in range(20):
        _, info = env.reset(options={"target": ON_FLOOR})
        heights.append(info["height"])
        _, _, _, _, info = env.step(STILL)
        assert abs(info["state"][3] - info["height"]) <= 0.1  # the per-step noise
    assert min(heights) >= 1.0 and max(heights) <= 1.8 and np.std(heights) > 0.1
    for fixed in (0.45, 1.05, 1.65):
        env = make_env(room, seed=0, camera_height=fixed, height_noise=0.0)
        _, info = env.reset(options={"target": ON_FLOOR})
        _, _, _, _, info = env.step(STILL)
        assert info["height"] == fixed and info["state"][3] == fixed
        assert env.camera.render_state(info["state"])[0].shape == (84, 84)
    env = make_env(room, seed=0, randomize_height=False, height_noise=0.0)
    assert env.reset(options={"target": ON_FLOOR})[1]["height"] == 1.65


def test_head_locked_mode_and_image_size(room):
    env = make_env(room, seed=0, head_enabled=False, image_size=100)
    obs, _ = env.reset(options={"target": ON_FLOOR})
    assert obs["depth"].shape == (5, 100, 100)
    for _ in range(3):
        obs, *_ = env.step(np.ones(5, np.float32))
        np.testing.assert_array_equal(obs["head"], [0.0, 0.0])
    assert env.observation_space.contains(obs)


def test_geodesic_distance_and_path_length(room):
    env = make_env(room, seed=0, height_noise=0.0)
    _, info = env.reset(options={"target": [4.5, 1.5, 0.75], "start": [1.0, 1.5, 0.0]})
    # the target is on the table: the path runs free to near the table, then straight to the
    # target (sim/occupancy.py), here along the straight line y = 1.5: 3.5 m
    assert info["shortest_path"] == pytest.approx(3.5, abs=0.1)
    assert info["geodesic_distance"] == pytest.approx(info["shortest_path"])
    _, _, _, _, info = env.step(np.array([1, 0, 0, 0, 0], np.float32))
    assert info["path_length"] == pytest.approx(0.2)
    assert info["geodesic_distance"] == pytest.approx(info["shortest_path"] - 0.2, abs=0.05)


def test_bad_arguments_say_what_is_wrong(room):
    with pytest.raises(ValueError, match="placement"):
        make_env(room, placement="cupboards")
    with pytest.raises(TypeError, match="scene must be"):
        SearchEnv(scene=3.5, target=cube())
    env = make_env(room)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(STILL)
    with pytest.raises(ValueError, match="does not fit"):
        env.reset(options={"target": ON_FLOOR, "start": [4.5, 1.5, 0.0]})  # inside the table


def _on_surfaces(surfaces, xyz) -> bool:
    return any(
        abs(s.z - xyz[2]) < 1e-6 and s.polygon.buffer(1e-6).contains(Point(xyz[:2]))
        for s in surfaces
    )


@pytest.mark.parametrize("placement", ["no-cabinets", "everywhere"])
def test_placement_schemes_on_a_generated_home(placement):
    env = SearchEnv(scene=3, placement=placement, seed=0)
    in_cabinet = []
    for _ in range(40):
        _, info = env.reset()
        low = [s for s in env.scene.surfaces if s.low_cabinet]
        assert low, "the home needs low cabinets for this test"
        assert _on_surfaces(env.scene.surfaces, info["target"])
        in_cabinet.append(_on_surfaces(low, info["target"]))
        assert env.agent.is_free(info["state"][:2])[0]  # collision-free start
    if placement == "no-cabinets":
        assert not any(in_cabinet)
    else:
        assert any(in_cabinet)


def test_a_pool_of_seeds_draws_homes_and_reseeding_repeats_them():
    env = SearchEnv(scene=[0, 1, 2], scene_repeat=1)
    names = {env.reset(seed=s)[1]["scene"] for s in range(6)}
    assert len(names) >= 2 and names <= {"home-0", "home-1", "home-2"}
    first = env.reset(seed=11)[1]
    again = env.reset(seed=11)[1]
    assert first["scene"] == again["scene"]
    np.testing.assert_array_equal(first["target"], again["target"])
    np.testing.assert_array_equal(first["state"], again["state"])
    env = SearchEnv(scene=[0, 1, 2], scene_repeat=3, seed=0)
    names = [env.reset()[1]["scene"] for _ in range(3)]
    assert len(set(names)) == 1  # three episodes on the same home


def test_a_mesh_file_is_a_scene_too(tmp_path, capsys):
    """A home exported to .glb loads through the any-mesh loader and renders the same frames."""
    from egoseek.cli import main
    from egoseek.sim.home import make_home
    from egoseek.sim.render import DepthCamera, camera_pose_from_state

    path = tmp_path / "home.glb"
    assert main(["scene", "export", "--seed", "3", "--out", str(path)]) == 0
    env = SearchEnv(scene=str(path), seed=0)
    _, info = env.reset()
    assert math.isfinite(info["shortest_path"]) and env.agent.is_free(info["state"][:2])[0]
    pose = camera_pose_from_state(info["state"])
    from_file = DepthCamera(env.scene.mesh).render(pose)[0]
    generated = DepthCamera(make_home(3).mesh).render(pose)[0]
    np.testing.assert_allclose(from_file, generated, atol=1e-5)


def test_gymnasium_env_checker_passes_without_warnings():
    import warnings

    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        check_env(SearchEnv(scene=3, seed=0), skip_render_check=True)


def test_env_config_and_keywords_build_the_same_env():
    """EnvConfig is the settings object; keyword arguments override its fields."""
    from egoseek.sim.task import EnvConfig

    config = EnvConfig(scene=[3], camera_height=1.2, randomize_height=False, height_noise=0.0)
    a = SearchEnv(config=config, seed=4)
    b = SearchEnv(scene=[3], camera_height=1.2, randomize_height=False, height_noise=0.0, seed=4)
    obs_a, info_a = a.reset()
    obs_b, info_b = b.reset()
    assert np.array_equal(obs_a["depth"], obs_b["depth"])
    assert np.array_equal(info_a["state"], info_b["state"])
    with pytest.raises(ValueError, match="camera_height"):
        SearchEnv(config=config, camera_height=9.0)
    with pytest.raises(TypeError):
        SearchEnv(config=config, head_hight=1.0)
