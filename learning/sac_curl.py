"""SAC + CURL for the search policy (the paper's section 4.2 and Appendix A, Table 2).

Read top to bottom: the networks (CURL's pixel encoder, the actor, the twin critic, the bilinear
contrastive head), then one ``update`` of the agent. The hyperparameters (``Config``, the paper's
values as defaults, and the ``cpu`` recipe's overrides) are in ``sac_config.py``; the training
loop (environment, replay, checkpoints, logging) is in ``train.py``.

Following CURL (Srinivas et al. 2020, github.com/MishaLaskin/curl): the critic owns the encoder
and trains it with the TD loss and the contrastive loss; the actor shares its conv layers but
never moves them (their output is detached); the key encoder of equation 3 is the critic target's
encoder, a momentum copy updated with ``encoder_tau``. The mask features and head angles are
concatenated after the encoder (section 4.2).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .replay import Batch, random_crop
from .sac_config import Config

MASK_DIM = 29  # [xc, yc, r, alpha, 5x5 mask]
HEAD_DIM = 2  # [tilt, pan]
ACTION_DIM = 5  # [dx, dy, dyaw, dtilt, dpan]


# -- networks --------------------------------------------------------------------------------


def mlp(in_dim: int, hidden_dim: int, out_dim: int, layers: int) -> nn.Sequential:
    """``layers`` Linear layers with ReLU between them."""
    dims = [in_dim] + [hidden_dim] * (layers - 1) + [out_dim]
    modules: list[nn.Module] = []
    for i in range(layers):
        modules.append(nn.Linear(dims[i], dims[i + 1]))
        if i < layers - 1:
            modules.append(nn.ReLU())
    return nn.Sequential(*modules)


def feature_dim(cfg: Config) -> int:
    """Width of ``features``: the latent, the mask features, the head (the memory's vector, the
    last action)."""
    from .memory import vector_width

    memory = vector_width(cfg)
    return (
        cfg.latent_dim + MASK_DIM + HEAD_DIM + memory + (ACTION_DIM if cfg.previous_action else 0)
    )


def memory_convs(cfg: Config) -> nn.Sequential:
    """Three stride-2 convs over the unpacked egocentric map (``memory.LAYERS`` channels)."""
    from .memory import LAYERS

    return nn.Sequential(
        nn.Conv2d(len(LAYERS), 16, 3, stride=2), nn.ReLU(),
        nn.Conv2d(16, 32, 3, stride=2), nn.ReLU(),
        nn.Conv2d(32, 32, 3, stride=2), nn.ReLU(),
    )  # fmt: skip


class Encoder(nn.Module):
    """CURL's pixel encoder: 3x3 convs (first stride 2) with ReLU, then fc, LayerNorm, tanh.

    Input: uint8 depth stacks ``[B, K, S, S]`` (and, with ``memory_size``, the unpacked maps
    ``[B, C, M, M]``, whose convs' output joins the depth's before the fc); output
    ``[B, latent_dim]``.
    """

    def __init__(self, cfg: Config):
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(cfg.history, cfg.conv_filters, 3, stride=2)]
        for _ in range(cfg.conv_layers - 1):
            layers += [nn.ReLU(), nn.Conv2d(cfg.conv_filters, cfg.conv_filters, 3, stride=1)]
        layers.append(nn.ReLU())
        self.convs = nn.Sequential(*layers)
        with torch.no_grad():
            n = self.convs(torch.zeros(1, cfg.history, cfg.crop_size, cfg.crop_size)).numel()
        self.memory_convs = memory_convs(cfg) if cfg.memory_size else None
        if self.memory_convs is not None:
            from .memory import LAYERS

            with torch.no_grad():
                probe = torch.zeros(1, len(LAYERS), cfg.memory_size, cfg.memory_size)
                n += self.memory_convs(probe).numel()
        self.fc = nn.Linear(n, cfg.latent_dim)
        self.norm = nn.LayerNorm(cfg.latent_dim)

    def forward(self, depth: torch.Tensor, memory: torch.Tensor | None = None,
                detach_convs: bool = False) -> torch.Tensor:  # fmt: skip
        h = self.convs(depth.float() / 255.0).flatten(1)
        if self.memory_convs is not None:
            h = torch.cat([h, self.memory_convs(memory).flatten(1)], dim=1)
        if detach_convs:
            h = h.detach()
        return torch.tanh(self.norm(self.fc(h)))


def features(encoder: Encoder, obs: dict, detach_convs: bool = False) -> torch.Tensor:
    """Section 4.2: the depth embedding concatenated with the mask features and head angles
    (and the memory's vector and the previous action, when the recipe has them). ``obs``:
    tensors ``depth``, ``mask``, ``head`` (``memory``, ``memory_vector``, ``prev_action``)."""
    parts = [encoder(obs["depth"], obs.get("memory"), detach_convs), obs["mask"], obs["head"]]
    for key in ("memory_vector", "prev_action"):
        if key in obs:
            parts.append(obs[key])
    return torch.cat(parts, dim=1)


class Actor(nn.Module):
    """Tanh-squashed Gaussian policy on the features. Its conv layers are the critic's (tied)."""

    def __init__(self, cfg: Config, convs: tuple[nn.Sequential, nn.Sequential | None]):
        super().__init__()
        self.encoder = Encoder(cfg)
        self.encoder.convs = convs[0]  # shared with the critic, never moved by the actor loss
        self.encoder.memory_convs = convs[1]
        self.trunk = mlp(feature_dim(cfg), cfg.hidden_dim, 2 * ACTION_DIM, cfg.hidden_layers)
        self.log_std_min, self.log_std_max = cfg.log_std_bounds

    def mean_action(self, obs: dict) -> torch.Tensor:
        """The deterministic action ``tanh(mu)`` (evaluation mode; draws no random numbers)."""
        h = features(self.encoder, obs, detach_convs=True)
        return torch.tanh(self.trunk(h).chunk(2, dim=-1)[0])

    def forward(self, obs: dict, generator: torch.Generator | None = None):
        """Returns ``(mean action, sampled action, log-prob of the sample)``, actions in [-1, 1]."""
        h = features(self.encoder, obs, detach_convs=True)
        mu, log_std = self.trunk(h).chunk(2, dim=-1)
        log_std = torch.tanh(log_std)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (log_std + 1)
        std = log_std.exp()
        noise = torch.randn(mu.shape, generator=generator, device=mu.device)
        pre_tanh = mu + noise * std
        log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        action = torch.tanh(pre_tanh)
        log_prob = log_prob - torch.log(F.relu(1 - action.pow(2)) + 1e-6).sum(-1)
        return torch.tanh(mu), action, log_prob


class Critic(nn.Module):
    """Twin Q heads on the features and the action; owns the encoder."""

    def __init__(self, cfg: Config):
        super().__init__()
        self.encoder = Encoder(cfg)
        in_dim = feature_dim(cfg) + ACTION_DIM
        self.q1 = mlp(in_dim, cfg.hidden_dim, 1, cfg.hidden_layers)
        self.q2 = mlp(in_dim, cfg.hidden_dim, 1, cfg.hidden_layers)

    def forward(self, obs: dict, action, detach_encoder=False):
        h = features(self.encoder, obs)
        if detach_encoder:
            h = h.detach()
        ha = torch.cat([h, action], dim=1)
        return self.q1(ha).squeeze(-1), self.q2(ha).squeeze(-1)


class Curl(nn.Module):
    """Equation 3: logits ``q^T W k`` between query and key embeddings of the same batch."""

    def __init__(self, latent_dim: int):
        super().__init__()
        self.W = nn.Parameter(torch.rand(latent_dim, latent_dim))

    def logits(self, query: torch.Tensor, key: torch.Tensor) -> torch.Tensor:
        logits = query @ (self.W @ key.T)  # [B, B]; row i's positive is column i
        return logits - logits.max(dim=1, keepdim=True).values  # for numerical stability


def soft_update(net: nn.Module, target: nn.Module, tau: float) -> None:
    """Polyak averaging: ``target <- tau * net + (1 - tau) * target``."""
    with torch.no_grad():
        for p, tp in zip(net.parameters(), target.parameters(), strict=True):
            tp.lerp_(p, tau)


# -- the agent -------------------------------------------------------------------------------


@dataclass
class Stats:
    """What one update measured (the latest value of each loss)."""

    values: dict[str, float] = field(default_factory=dict)


class SacCurl:
    """The networks, their optimisers, and the update step."""

    def __init__(self, cfg: Config, device: str = "cpu", seed: int = 0):
        self.cfg = cfg
        self.device = torch.device(device)
        torch.manual_seed(seed)
        self.critic = Critic(cfg).to(self.device)
        self.critic_target = copy.deepcopy(self.critic)
        convs = (self.critic.encoder.convs, self.critic.encoder.memory_convs)
        self.actor = Actor(cfg, convs).to(self.device)
        self.curl = Curl(cfg.latent_dim).to(self.device)
        self.log_alpha = torch.tensor(math.log(cfg.init_alpha), device=self.device).requires_grad_()
        self.target_entropy = -float(ACTION_DIM)  # -|A|
        actor_params = [p for n, p in self.actor.named_parameters() if "convs" not in n]
        self.actor_opt = torch.optim.Adam(actor_params, lr=cfg.actor_lr, betas=cfg.actor_betas)
        self.critic_opt = torch.optim.Adam(
            self.critic.parameters(), lr=cfg.critic_lr, betas=cfg.critic_betas
        )
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=cfg.alpha_lr, betas=cfg.alpha_betas)
        self.curl_opt = torch.optim.Adam(
            [*self.critic.encoder.parameters(), *self.curl.parameters()], lr=cfg.encoder_lr
        )
        # behaviour cloning trains the critic's encoder with the actor's trunk (CPU recipe)
        self.bc_opt = torch.optim.Adam(
            [*self.critic.encoder.parameters(), *self.actor.trunk.parameters()], lr=cfg.actor_lr
        )
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.updates = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp()

    def tensors(self, batch: Batch, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """Crop the batch (independent crops for obs, next obs and the CURL key) and move it."""
        size = self.cfg.crop_size

        def t(x, dtype=torch.float32):
            return torch.as_tensor(np.ascontiguousarray(x), device=self.device, dtype=dtype)

        obs = {"depth": t(random_crop(batch.depth, size, rng), torch.uint8),
               "mask": t(batch.mask), "head": t(batch.head)}  # fmt: skip
        next_obs = {"depth": t(random_crop(batch.next_depth, size, rng), torch.uint8),
                    "mask": t(batch.next_mask), "head": t(batch.next_head)}  # fmt: skip
        if self.cfg.memory_size:
            from .memory import unpack

            obs["memory"], next_obs["memory"] = (
                t(unpack(batch.memory)),
                t(unpack(batch.next_memory)),
            )
            obs["memory_vector"] = t(batch.memory_vector)
            next_obs["memory_vector"] = t(batch.next_memory_vector)
        if self.cfg.previous_action:
            obs["prev_action"], next_obs["prev_action"] = t(batch.prev_action), t(batch.action)
        return {
            "obs": obs,
            "next_obs": next_obs,
            "key_depth": t(random_crop(batch.depth, size, rng), torch.uint8),
            "action": t(batch.action),
            "expert": t(batch.expert),
            "reward": t(batch.reward),
            "done": t(batch.done),
            "demo": t(batch.demo, torch.bool),
        }

    def update_critic(self, b: dict[str, torch.Tensor]) -> float:
        with torch.no_grad():
            _, next_action, next_log_prob = self.actor(b["next_obs"], self.generator)
            tq1, tq2 = self.critic_target(b["next_obs"], next_action)
            target_v = torch.min(tq1, tq2) - self.alpha * next_log_prob
            target_q = b["reward"] + (1 - b["done"]) * self.cfg.gamma * target_v
        q1, q2 = self.critic(b["obs"], b["action"])
        loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return loss.item()

    def update_actor_and_alpha(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        mean, action, log_prob = self.actor(b["obs"], self.generator)
        q1, q2 = self.critic(b["obs"], action, detach_encoder=True)
        loss = (self.alpha.detach() * log_prob - torch.min(q1, q2)).mean()
        bc = torch.zeros((), device=self.device)
        if self.cfg.bc_weight > 0 and bool(b["demo"].any()):
            bc = (mean[b["demo"]] - b["expert"][b["demo"]]).pow(2).sum(-1).mean()
        self.actor_opt.zero_grad(set_to_none=True)
        (loss + self.cfg.bc_weight * bc).backward()
        self.actor_opt.step()

        alpha_loss = (self.alpha * (-log_prob - self.target_entropy).detach()).mean()
        self.alpha_opt.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_opt.step()
        return {
            "actor_loss": loss.item(),
            "bc_loss": bc.item(),
            "alpha": self.alpha.item(),
            "entropy": -log_prob.mean().item(),
        }

    def update_curl(self, b: dict[str, torch.Tensor]) -> dict[str, float]:
        memory = b["obs"].get("memory")  # the map is not augmented: the same for both views
        query = self.critic.encoder(b["obs"]["depth"], memory)
        with torch.no_grad():
            key = self.critic_target.encoder(b["key_depth"], memory)
        logits = self.curl.logits(query, key)
        labels = torch.arange(logits.shape[0], device=self.device)
        loss = self.cfg.curl_weight * F.cross_entropy(logits, labels)
        self.curl_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.curl_opt.step()
        accuracy = (logits.argmax(1) == labels).float().mean().item()
        return {"curl_loss": loss.item(), "curl_accuracy": accuracy}

    def update_targets(self) -> None:
        soft_update(self.critic.q1, self.critic_target.q1, self.cfg.critic_tau)
        soft_update(self.critic.q2, self.critic_target.q2, self.cfg.critic_tau)
        soft_update(self.critic.encoder, self.critic_target.encoder, self.cfg.encoder_tau)

    def update(self, batch: Batch, rng: np.random.Generator) -> dict[str, float]:
        """One SAC + CURL update (CURL's schedule: actor and targets every second update)."""
        b = self.tensors(batch, rng)
        stats = {"critic_loss": self.update_critic(b)}
        warm = self.updates >= self.cfg.actor_warmup_updates
        if warm and self.updates % self.cfg.actor_update_every == 0:
            stats.update(self.update_actor_and_alpha(b))
        if self.updates % self.cfg.target_update_every == 0:
            self.update_targets()
        if self.cfg.curl_weight > 0:
            stats.update(self.update_curl(b))
        self.updates += 1
        return stats

    def update_bc(self, batch: Batch, rng: np.random.Generator) -> float:
        """Behaviour cloning of actor and encoder (CPU recipe's warm start on demonstrations)."""
        b = self.tensors(batch, rng)
        h = features(self.critic.encoder, b["obs"])
        mu, _ = self.actor.trunk(h).chunk(2, dim=-1)
        loss = (torch.tanh(mu) - b["expert"]).pow(2).sum(-1).mean()
        self.bc_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.bc_opt.step()
        self.actor.encoder.fc.load_state_dict(self.critic.encoder.fc.state_dict())
        self.actor.encoder.norm.load_state_dict(self.critic.encoder.norm.state_dict())
        return loss.item()

    # -- acting and checkpoints --------------------------------------------------------------

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], deterministic: bool) -> np.ndarray:
        """One action for one observation: ``depth`` uint8 ``[K, crop, crop]`` (already cropped),
        ``mask``, ``head`` (``memory`` packed ``[M, M]``, ``prev_action``), see ``obs_tensors``."""
        o = obs_tensors(obs, self.device)
        if deterministic:
            return self.actor.mean_action(o)[0].cpu().numpy().astype(np.float32)
        return self.actor(o, self.generator)[1][0].cpu().numpy().astype(np.float32)

    def state_dict(self) -> dict:
        state = {
            "critic": self.critic.state_dict(),
            "critic_target": self.critic_target.state_dict(),
            "actor": self.actor.state_dict(),
            "curl": self.curl.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "alpha_opt": self.alpha_opt.state_dict(),
            "curl_opt": self.curl_opt.state_dict(),
            "bc_opt": self.bc_opt.state_dict(),
            "generator": self.generator.get_state(),
            "updates": self.updates,
        }
        return state

    def load_state_dict(self, state: dict) -> None:
        for name in ("critic", "critic_target", "actor", "curl"):
            getattr(self, name).load_state_dict(state[name])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        for name in ("actor_opt", "critic_opt", "alpha_opt", "curl_opt", "bc_opt"):
            getattr(self, name).load_state_dict(state[name])
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])


def obs_tensors(obs: dict[str, np.ndarray], device) -> dict[str, torch.Tensor]:
    """One prepared observation (numpy, no batch axis) as the networks' batch of one; a packed
    ``memory`` map is unpacked."""
    out = {"depth": torch.as_tensor(np.ascontiguousarray(obs["depth"][None]), device=device)}
    for key in ("mask", "head", "memory_vector", "prev_action"):
        if key in obs:
            out[key] = torch.as_tensor(np.asarray(obs[key], np.float32)[None], device=device)
    if "memory" in obs:
        from .memory import unpack

        out["memory"] = torch.as_tensor(unpack(np.asarray(obs["memory"])[None]), device=device)
    return out
