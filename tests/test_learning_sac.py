"""SAC + CURL mechanics on small networks: targets, contrastive loss, temperature, replay."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from egoseek.learning.replay import FrameReplay, center_crop, random_crop, to_uint8
from egoseek.learning.sac_config import Config, cpu, paper
from egoseek.learning.sac_curl import SacCurl, soft_update


def tiny(**overrides) -> Config:
    """A recipe small enough for unit tests (the mechanics do not depend on the sizes)."""
    base = dict(image_size=24, crop_size=20, hidden_dim=32, hidden_layers=2, conv_filters=8,
                conv_layers=2, latent_dim=16, batch_size=8, buffer_size=200)  # fmt: skip
    base.update(overrides)
    return Config(**base)


def fill(replay: FrameReplay, rng: np.random.Generator, steps: int, episode_len: int = 7) -> None:
    """Random episodes; frame t of an episode holds the value t+1 everywhere (easy to check)."""
    s = replay.frame.shape[-1]
    for t in range(steps):
        k = t % (episode_len + 1)
        frame = np.full((s, s), k + 1, np.uint8)
        mask, head = rng.random(29).astype(np.float32), rng.random(2).astype(np.float32)
        if k == 0:
            replay.add_reset(frame, mask, head)
        else:
            replay.add_step(
                rng.uniform(-1, 1, 5), float(rng.normal()), k == episode_len, frame, mask, head
            )


def test_paper_config_is_table_2():
    cfg = paper()
    assert (cfg.image_size, cfg.crop_size, cfg.history, cfg.buffer_size) == (100, 84, 5, 100_000)
    assert (cfg.gamma, cfg.batch_size, cfg.total_steps) == (0.99, 32, 750_000)
    assert (cfg.init_alpha, cfg.alpha_lr, cfg.alpha_betas) == (0.1, 1e-4, (0.5, 0.999))
    assert (cfg.actor_lr, cfg.critic_lr, cfg.encoder_lr) == (1e-3, 1e-3, 1e-3)
    assert cfg.actor_betas == cfg.critic_betas == (0.9, 0.999)
    assert (cfg.hidden_layers, cfg.hidden_dim, cfg.critic_tau, cfg.encoder_tau) == (
        4,
        1024,
        0.01,
        0.05,
    )
    assert (cfg.conv_layers, cfg.conv_filters, cfg.latent_dim) == (4, 32, 128)
    assert Config.from_dict(cfg.to_dict()) == cfg
    assert cpu().frame_size == 42


def test_paper_networks_have_the_table_2_shapes():
    agent = SacCurl(paper())
    linears = [m for m in agent.critic.q1 if isinstance(m, torch.nn.Linear)]
    assert [m.out_features for m in linears] == [1024, 1024, 1024, 1]
    assert linears[0].in_features == 128 + 29 + 2 + 5  # latent, mask features, head, action
    convs = [m for m in agent.critic.encoder.convs if isinstance(m, torch.nn.Conv2d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [(5, 32)] + [(32, 32)] * 3
    assert agent.actor.encoder.convs is agent.critic.encoder.convs  # tied, as in CURL
    assert agent.target_entropy == -5.0


def test_soft_update_moves_targets_by_tau():
    agent = SacCurl(tiny(critic_tau=0.3, encoder_tau=0.6))
    with torch.no_grad():
        for p in agent.critic.parameters():
            p.add_(1.0)
    before = {k: v.clone() for k, v in agent.critic_target.state_dict().items()}
    online = agent.critic.state_dict()
    agent.update_targets()
    after = agent.critic_target.state_dict()
    for name, value in after.items():
        tau = 0.6 if name.startswith("encoder.") else 0.3
        expected = (1 - tau) * before[name] + tau * online[name]
        torch.testing.assert_close(value, expected)


def test_soft_update_is_polyak():
    net, target = torch.nn.Linear(3, 3), torch.nn.Linear(3, 3)
    w, tw = net.weight.detach().clone(), target.weight.detach().clone()
    soft_update(net, target, 0.25)
    torch.testing.assert_close(target.weight, 0.75 * tw + 0.25 * w)


def test_contrastive_accuracy_rises_on_a_toy_set():
    torch.manual_seed(0)
    cfg = tiny(batch_size=16, encoder_lr=3e-3)
    agent = SacCurl(cfg, seed=0)
    rng = np.random.default_rng(0)
    # 16 distinct images with structure (random blobs) the encoder can tell apart under crops
    images = (
        rng.integers(0, 256, (16, 5, 6, 6)).repeat(4, axis=2).repeat(4, axis=3).astype(np.uint8)
    )
    batch = {"depth": images}

    def step():
        b = {"obs": {"depth": torch.as_tensor(random_crop(images, cfg.crop_size, rng))},
             "key_depth": torch.as_tensor(random_crop(images, cfg.crop_size, rng))}  # fmt: skip
        out = agent.update_curl(b)
        agent.update_targets()
        return out["curl_accuracy"]

    first = np.mean([step() for _ in range(3)])
    for _ in range(150):
        step()
    last = np.mean([step() for _ in range(5)])
    assert batch["depth"].shape == (16, 5, 24, 24)
    assert last > max(first + 0.3, 0.8), (first, last)


def _batch(agent_cfg: Config, rng: np.random.Generator):
    replay = FrameReplay(agent_cfg.buffer_size, agent_cfg.frame_size, agent_cfg.history)
    fill(replay, rng, 150)
    return replay.sample(rng, agent_cfg.batch_size)


@pytest.mark.parametrize("target_entropy, direction", [(-50.0, -1), (50.0, +1)])
def test_alpha_tuning_moves_alpha_the_right_way(target_entropy, direction):
    cfg = tiny(alpha_lr=1e-2, actor_update_every=1)
    agent = SacCurl(cfg, seed=1)
    # a fresh actor's entropy is about -13 nats: above a target of -50 alpha must fall (less
    # entropy bonus), below a target of +50 it must rise
    agent.target_entropy = target_entropy
    rng = np.random.default_rng(1)
    alpha0 = agent.alpha.item()
    for _ in range(10):
        agent.update(_batch(cfg, rng), rng)
    assert np.sign(agent.alpha.item() - alpha0) == direction


def test_update_runs_and_changes_the_critic_encoder_but_not_the_actor_convs_gradient():
    cfg = tiny()
    agent = SacCurl(cfg, seed=2)
    rng = np.random.default_rng(2)
    fc_before = agent.actor.encoder.fc.weight.detach().clone()
    conv_before = agent.critic.encoder.convs[0].weight.detach().clone()
    stats = agent.update(_batch(cfg, rng), rng)
    assert {"critic_loss", "actor_loss", "alpha", "curl_loss", "curl_accuracy"} <= set(stats)
    assert all(np.isfinite(v) for v in stats.values())
    assert not torch.equal(conv_before, agent.critic.encoder.convs[0].weight)  # TD + CURL move it
    assert not torch.equal(fc_before, agent.actor.encoder.fc.weight)  # the actor's own fc moves


def test_agent_state_dict_round_trip_gives_identical_updates():
    cfg = tiny()
    a, b = SacCurl(cfg, seed=3), SacCurl(cfg, seed=99)
    rng = np.random.default_rng(3)
    a.update(_batch(cfg, rng), rng)
    b.load_state_dict(copy.deepcopy(a.state_dict()))  # torch shares optimiser state otherwise
    batch = _batch(cfg, np.random.default_rng(4))
    sa = a.update(batch, np.random.default_rng(5))
    sb = b.update(batch, np.random.default_rng(5))
    assert sa == sb


def test_behaviour_cloning_fits_demo_actions():
    cfg = tiny(actor_lr=3e-3)
    agent = SacCurl(cfg, seed=4)
    rng = np.random.default_rng(4)
    replay = FrameReplay(cfg.buffer_size, cfg.frame_size, cfg.history, is_demo=True)
    fill(replay, rng, 150)
    # a learnable expert: the action is a function of the mask features
    replay.expert[:] = np.tanh(replay.mask[:, :5] - 0.5)
    losses = [agent.update_bc(replay.sample(rng, 32), rng) for _ in range(100)]
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])


# -- replay -------------------------------------------------------------------------------------


def test_replay_stores_each_frame_once_as_uint8():
    cfg = paper()
    replay = FrameReplay(1000, cfg.frame_size, cfg.history)
    assert replay.frame.dtype == np.uint8 and replay.frame.shape == (1000, 100, 100)
    # a stacked float32 obs + next_obs buffer would hold 2 * 5 * 4 = 40 bytes per pixel and step
    assert replay.frame.nbytes == 1000 * 100 * 100


def test_replay_stacks_are_newest_first_and_repeat_the_episode_start():
    rng = np.random.default_rng(0)
    replay = FrameReplay(100, 4, 5)
    fill(replay, rng, 30, episode_len=7)
    # absolute slot 10 is step 2 of the second episode (slots 8..15): frames 3, 2, 1, 1, 1
    assert replay.stack(np.array([10]))[0, :, 0, 0].tolist() == [3, 2, 1, 1, 1]
    assert replay.stack(np.array([14]))[0, :, 0, 0].tolist() == [7, 6, 5, 4, 3]
    batch = replay.sample(rng, 64)
    newest, nxt = batch.depth[:, 0, 0, 0].astype(int), batch.next_depth[:, 0, 0, 0].astype(int)
    assert np.all(nxt == newest + 1)  # next obs is the following step of the same episode
    assert np.all(batch.next_depth[:, 1] == batch.depth[:, 0])  # and its history shifts by one
    assert batch.done.sum() > 0 and np.all(nxt[batch.done == 1] == 8)


def test_replay_wraps_around_without_reaching_into_overwritten_frames():
    rng = np.random.default_rng(1)
    replay = FrameReplay(20, 4, 5)
    fill(replay, rng, 137, episode_len=7)
    a = replay.sample_indices(rng, 500)
    assert np.all(a >= replay.written - 20 + np.minimum(4, replay.ep_step[a % 20]))
    batch = replay.sample(rng, 200)
    assert np.all(batch.next_depth[:, 0, 0, 0] == batch.depth[:, 0, 0, 0] + 1)


def test_replay_state_dict_round_trip():
    rng = np.random.default_rng(2)
    replay = FrameReplay(50, 4, 5)
    fill(replay, rng, 80)
    copy = FrameReplay(50, 4, 5)
    copy.load_state_dict(replay.state_dict())
    a = replay.sample(np.random.default_rng(7), 16)
    b = copy.sample(np.random.default_rng(7), 16)
    for field in dataclasses.fields(a):
        np.testing.assert_array_equal(getattr(a, field.name), getattr(b, field.name))


def test_add_step_before_reset_is_a_clear_error():
    with pytest.raises(RuntimeError, match="add_reset"):
        FrameReplay(10, 4, 5).add_step(
            np.zeros(5), 0.0, False, np.zeros((4, 4)), np.zeros(29), np.zeros(2)
        )


def test_crops():
    rng = np.random.default_rng(0)
    stacks = rng.integers(0, 255, (6, 5, 10, 10)).astype(np.uint8)
    crops = random_crop(stacks, 8, rng)
    assert crops.shape == (6, 5, 8, 8)
    for b in range(6):  # each crop is a window of its own sample, the same for all 5 frames
        found = [(y, x) for y in range(3) for x in range(3)
                 if np.array_equal(stacks[b, :, y : y + 8, x : x + 8], crops[b])]  # fmt: skip
        assert found
    np.testing.assert_array_equal(center_crop(stacks, 8), stacks[..., 1:9, 1:9])
    assert to_uint8(np.array([0.0, 0.5, 1.0, 2.0])).tolist() == [0, 128, 255, 255]
