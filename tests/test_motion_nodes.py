"""The replanner and motion nodes in a real graph with the real camera and policy nodes."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from egoseek.messages import (
    BodyPose,
    CharacterPose,
    GenerateReply,
    GenerateRequest,
    HeadCommand,
    Plan,
)
from egoseek.motion.measures import bench_plans

PFNN_DIR = Path(__file__).resolve().parents[2] / "shared" / "pfnn" / "network"


@pytest.mark.timeout(120)
def test_one_episode_through_camera_policy_replanner_and_motion(hub, spawn_node, make_node):
    scene = {"scene_seed": 3}
    camera = spawn_node(
        "egoseek.nodes.camera", "camera", {**scene, "seed": 5, "max_steps": 9, "rate": 0.0}
    )
    policy = spawn_node("egoseek.nodes.policy", "policy", {"policy": "random", "stream": False})
    motion = spawn_node("egoseek.nodes.motion", "motion", {"character": "fetch", "rate": 50.0})
    watcher = make_node("watcher")
    got: dict[str, list] = {"plan": [], "body": [], "character": [], "head": []}
    watcher.subscribe("plan", Plan, got["plan"].append)
    watcher.subscribe("body/pose", BodyPose, got["body"].append)
    watcher.subscribe("character/pose", CharacterPose, got["character"].append)
    watcher.subscribe("head/command", HeadCommand, got["head"].append)
    for name in ("camera", "policy", "motion"):
        hub.wait_for_node(name, timeout=60)
    replanner = spawn_node(
        "egoseek.nodes.replanner",
        "replanner",
        {
            **scene,
            "character": "fetch",
            "T": 4,
            "M": 3,
            "episodes": 1,
            "rate": 0.0,
            "max_steps": 30,
            "wait_for": "nobody/ready",  # no such node: it says so and starts anyway
            "wait_timeout": 1.0,
        },
    )
    finished = watcher.spin_until(lambda: replanner.poll() is not None, timeout=90)
    logs = "\n".join(p.output() for p in (camera, policy, motion, replanner))
    assert finished and replanner.poll() == 0, logs
    assert "nobody/ready" in replanner.output() and "starting without it" in replanner.output()
    watcher.spin_until(lambda: len(got["body"]) >= 9, timeout=10)

    plans = got["plan"]
    assert len(plans) >= 3, logs
    assert all(p.execute_steps >= 1 and p.states.shape[1] == 6 for p in plans)
    assert [p.plan_id for p in plans] == list(range(1, len(plans) + 1))
    # each plan starts where the last one's executed part ended
    for before, after in zip(plans, plans[1:], strict=False):
        assert np.allclose(after.states[0], before.states[before.execute_steps])
    bodies = got["body"]
    assert [b.step for b in bodies[:9]] == list(range(1, 10))
    executed = np.concatenate([p.states[1 : p.execute_steps + 1] for p in plans])
    assert np.allclose([[b.x, b.y, b.yaw] for b in bodies], executed[: len(bodies), :3])
    assert all(b.height == pytest.approx(1.05) for b in bodies)  # fetch's camera
    pose = got["character"][0]
    assert pose.character == "fetch" and pose.joints.shape == (len(pose.joint_names), 3)
    assert len(got["head"]) >= 9
    assert re.search(r"episode \d+: (timeout|success) after \d+ steps", replanner.output())


def test_motion_node_refuses_a_bad_plan_and_keeps_serving(hub, spawn_node, make_node):
    motion = spawn_node("egoseek.nodes.motion", "motion", {"character": "biped", "rate": 50.0})
    hub.wait_for_node("motion", timeout=60)
    client_node = make_node("caller")
    client = client_node.client("motion/generate", GenerateRequest, GenerateReply)
    bad = Plan(0.0, np.zeros((1, 6)), np.zeros((0, 5), np.float32), 1, 1)
    client_node.publisher("plan", Plan).publish(bad)
    with pytest.raises(Exception, match="T >= 1"):
        client.call(GenerateRequest(states=np.zeros((1, 6)), M=1), timeout=10)
    states = np.zeros((5, 6))
    states[:, 0] = np.arange(5) * 0.1
    reply = client.call(GenerateRequest(states=states, M=2, reset=True), timeout=10)
    assert reply.roots.shape == (2, 4) and reply.joints.shape == (2, 18, 3)
    assert reply.joint_names[0] == "pelvis" and motion.poll() is None


def test_motion_node_exits_2_without_pfnn_weights(hub, spawn_node):
    motion = spawn_node("egoseek.nodes.motion", "motion", {"character": "pfnn"})
    assert motion.wait(timeout=60) == 2
    assert "--pfnn-weights" in motion.output()


def test_motion_node_plays_out_a_plan_nobody_asked_for(hub, spawn_node, make_node):
    """A plan from elsewhere (a replayed log) is generated on the spot; rate 0 = all at once."""
    spawn_node("egoseek.nodes.motion", "motion", {"character": "fetch", "rate": 0.0})
    hub.wait_for_node("motion", timeout=60)
    node = make_node("planner")
    bodies: list[BodyPose] = []
    node.subscribe("body/pose", BodyPose, bodies.append)
    plans = node.publisher("plan", Plan)
    states = np.zeros((6, 6))
    states[:, 0] = np.arange(6) * 0.1
    plan = Plan(0.0, states, np.zeros((5, 5), np.float32), 7, 3, episode=4, step=0)
    assert node.spin_until(lambda: (plans.publish(plan), len(bodies) >= 3)[1], timeout=20)
    assert [b.step for b in bodies[:3]] == [1, 2, 3] and {b.episode for b in bodies} == {4}
    assert np.allclose([b.x for b in bodies[:3]], [0.1, 0.2, 0.3])


@pytest.mark.timeout(120)
def test_replanner_survives_the_policy_node_going_away(hub, spawn_node, make_node):
    scene = {"scene_seed": 3}
    spawn_node("egoseek.nodes.camera", "camera", {**scene, "rate": 0.0, "max_steps": 0})
    policy_params = {"policy": "random", "stream": False}
    policy = spawn_node("egoseek.nodes.policy", "policy", policy_params)
    spawn_node("egoseek.nodes.motion", "motion", {"character": "biped", "rate": 0.0})
    for name in ("camera", "policy", "motion"):
        hub.wait_for_node(name, timeout=60)
    replanner = spawn_node(
        "egoseek.nodes.replanner",
        "replanner",
        {**scene, "T": 3, "M": 2, "rate": 0.0, "timeout": 1.0, "max_steps": 100000},
    )
    watcher = make_node("watcher")
    plans: list[Plan] = []
    watcher.subscribe("plan", Plan, plans.append)
    assert watcher.spin_until(lambda: len(plans) >= 3, timeout=60), replanner.output()
    policy.stop()
    replanner.wait_for_output("trying again", timeout=30)
    assert replanner.poll() is None
    spawn_node("egoseek.nodes.policy", "policy", policy_params)
    resumed = len(plans)
    assert watcher.spin_until(lambda: len(plans) >= resumed + 3, timeout=60), replanner.output()
    for before, after in zip(plans[resumed:], plans[resumed + 1 :], strict=False):
        assert np.allclose(after.states[0], before.states[before.execute_steps])


def wall_room(folder: Path) -> Path:
    """A mesh scene: an 8 x 4 m floor with a 0.6 m thick wall across it from x = 1.7 to 2.3."""
    floor = trimesh.creation.box(extents=[8.0, 4.0, 0.02])
    floor.apply_translation([2.0, 0.0, -0.01])
    wall = trimesh.creation.box(extents=[0.6, 3.0, 0.8])
    wall.apply_translation([2.0, 0.0, 0.4])
    path = folder / "wall.ply"
    trimesh.util.concatenate([floor, wall]).export(path)
    return path


@pytest.mark.skipif(not PFNN_DIR.is_dir(), reason=f"PFNN weights not found at {PFNN_DIR}")
@pytest.mark.timeout(120)
def test_motion_node_keeps_pfnns_footprint_out_of_the_scenes_furniture(
    hub, spawn_node, make_node, tmp_path
):
    """Over ``motion/generate`` (the replanner in another process) pfnn still gets the scene's
    clearance: a plan walking through the wall stops the body before it."""
    params = {"character": "pfnn", "pfnn_weights": str(PFNN_DIR), "rate": 0.0}
    motion = spawn_node(
        "egoseek.nodes.motion", "motion", {**params, "scene_path": str(wall_room(tmp_path))}
    )
    hub.wait_for_node("motion", timeout=60)
    plan = bench_plans()["line"]  # 0.8 m/s along +x to x = 2.9 m: through the wall
    assert plan[:, 0].max() > 2.3
    client = make_node("caller").client("motion/generate", GenerateRequest, GenerateReply)
    reply = client.call(GenerateRequest(states=plan, M=len(plan) - 1, reset=True), timeout=60)
    assert np.asarray(reply.contacts).shape == (len(plan) - 1, 4)  # heel and toe of each foot
    x = np.asarray(reply.roots)[:, 0]
    assert x.max() < 1.7 - 0.25 + 0.01, motion.output()  # the footprint stays out of the wall
    assert x[-1] > 1.2  # it walked up to the wall
    assert "kept out of the scene's furniture" in motion.output()
