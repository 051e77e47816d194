"""The policy node in a real graph: a hub, the node as its own process, real sockets."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from egoseek.learning.policy import PolicyError, load_policy, policy_payload
from egoseek.learning.sac_config import cpu
from egoseek.learning.sac_curl import SacCurl
from egoseek.learning.serving import PolicyServer
from egoseek.messages import Action, ActReply, ActRequest, DepthImage, HeadState
from egoseek.sim.mask_features import mask_features

NODE = "egoseek.nodes.policy"


@pytest.fixture
def policy_file(tmp_path):
    cfg = cpu()
    cfg = type(cfg)(
        **{
            **cfg.to_dict(),
            "hidden_dim": 16,
            "latent_dim": 8,
            "conv_filters": 4,
            "memory_size": 0,
            "previous_action": False,
        }
    )  # stateless: one obs, one action
    payload = policy_payload(SacCurl(cfg, seed=0), recipe="cpu", steps=0, seed=0,
                             head_enabled=True, wall_s=0.0)  # fmt: skip
    path = tmp_path / "policy.pt"
    torch.save(payload, path)
    return path


def frames(seed: int, n: int = 5) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    depth = rng.random((n, 84, 84), dtype=np.float32)
    mask = np.zeros((84, 84), np.uint8)
    mask[30:40, 50:60] = 1
    return depth, mask


def test_policy_node_serves_act_deterministically(policy_file, spawn_node, make_node):
    proc = spawn_node(NODE, params={"policy": str(policy_file), "stream": False})
    client = make_node("caller").client("policy/act", ActRequest, ActReply)
    assert client.wait_for_service(20.0), proc.output()
    depth, mask = frames(0)
    req = ActRequest(depth=depth, mask_features=mask_features(mask), tilt=-0.2, pan=0.3)
    first, second = client.call(req, timeout=10.0), client.call(req, timeout=10.0)
    np.testing.assert_array_equal(first.action, second.action)
    # the node gives what the library gives in-process for the same observation
    local = load_policy(policy_file).act(
        {"depth": depth, "mask": mask_features(mask), "head": np.array([-0.2, 0.3], np.float32)}
    )
    np.testing.assert_allclose(first.action, local, atol=1e-6)
    # a malformed request gets an error reply, and the node keeps serving
    with pytest.raises(Exception, match="must be"):
        client.call(ActRequest(depth=depth[:2], mask_features=mask_features(mask)), timeout=10.0)
    assert np.array_equal(client.call(req, timeout=10.0).action, first.action)


def test_policy_node_streams_depth_to_actions(policy_file, spawn_node, make_node):
    spawn_node(NODE, params={"policy": str(policy_file)})
    probe = make_node("probe")
    actions: list[Action] = []
    probe.subscribe("policy/action", Action, actions.append)
    depth_pub = probe.publisher("camera/depth", DepthImage)
    head_pub = probe.publisher("head/state", HeadState)
    depth, mask = frames(1, n=8)

    def send(step: int) -> None:
        head_pub.publish(HeadState(stamp=probe.now(), pan=0.1, tilt=-0.1))
        depth_pub.publish(DepthImage(stamp=float(step), depth=depth[step % 8], mask=mask,
                                     episode=1, step=step))  # fmt: skip

    # the subscription may come up after the first messages: keep sending until actions flow
    step = 0
    while not probe.spin_until(lambda: len(actions) > 0, 0.5) and step < 40:
        send(step)
        step += 1
    assert actions, "no policy/action came back"
    for _ in range(6):
        step += 1
        send(step)
    assert probe.spin_until(lambda: actions[-1].step == step, 10.0)
    last = actions[-1]
    assert last.values.shape == (5,) and np.all(np.abs(last.values) <= 1) and last.episode == 1


def test_policy_server_streams_frames_into_an_observation_history(policy_file):
    """camera/depth frames enter the one ObservationHistory (tests/test_sim_observation.py): filled
    at an episode's first frame, newest first; the head from head/state once one came."""
    server = PolicyServer(load_policy(policy_file))
    depth, mask = frames(2, n=7)
    seen = []
    server.policy.act = lambda obs, deterministic=True, info=None: (
        seen.append(obs) or np.zeros(5, np.float32)
    )
    for step in range(7):
        server.on_depth(DepthImage(stamp=0.0, depth=depth[step], mask=mask, episode=3, step=step,
                                   pan=0.2, tilt=-0.3))  # fmt: skip
    np.testing.assert_array_equal(seen[0]["depth"], np.repeat(depth[:1], 5, axis=0))  # reset fill
    np.testing.assert_array_equal(seen[-1]["depth"], depth[[6, 5, 4, 3, 2]])  # newest first
    np.testing.assert_array_equal(seen[-1]["head"], np.array([-0.3, 0.2], np.float32))
    server.on_head(HeadState(stamp=0.0, pan=0.5, tilt=0.1))
    server.on_depth(DepthImage(stamp=0.0, depth=depth[0], mask=mask, episode=4, step=0))
    np.testing.assert_array_equal(seen[-1]["depth"], np.repeat(depth[:1], 5, axis=0))  # new episode
    np.testing.assert_array_equal(seen[-1]["head"], np.array([0.1, 0.5], np.float32))
    np.testing.assert_array_equal(seen[-1]["mask"], mask_features(mask))
    with pytest.raises(ValueError, match="square"):
        server.on_depth(DepthImage(stamp=0.0, depth=np.zeros((4, 6), np.float32),
                                   mask=np.zeros((4, 6), np.uint8)))  # fmt: skip


def test_policy_node_refuses_frontier_and_a_missing_policy(spawn_node, tmp_path):
    with pytest.raises(ValueError, match="frontier"):
        PolicyServer(load_policy("frontier"))
    with pytest.raises(PolicyError):
        load_policy(tmp_path / "missing.pt")
    proc = spawn_node(NODE, params={"policy": str(tmp_path / "missing.pt")})
    assert proc.wait(30.0) == 2
    assert "unknown policy" in proc.output()


def test_policy_node_serves_the_shipped_policy(spawn_node, make_node):
    spawn_node(NODE, params={"stream": False})  # policy: search, the shipped learned searcher
    client = make_node("caller").client("policy/act", ActRequest, ActReply)
    assert client.wait_for_service(20.0)
    depth, mask = frames(3)
    state = np.array([1.0, 2.0, 0.3, 1.65, -0.2, 0.1])  # odometry, for a policy with a map
    req = ActRequest(depth=depth, mask_features=mask_features(mask), tilt=-0.2, pan=0.1,
                     state=state, episode=1)  # fmt: skip
    reply = client.call(req, timeout=10.0)
    assert reply.action.shape == (5,) and np.all(np.abs(reply.action) <= 1)
    assert load_policy("search").needs_state  # the learned searcher keeps a map
    with pytest.raises(Exception, match="odometry"):
        client.call(ActRequest(depth=depth, mask_features=mask_features(mask)), timeout=10.0)
    assert client.call(req, timeout=10.0).action.shape == (5,)  # and it keeps serving
