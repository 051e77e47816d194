"""SAC + CURL for the search policy (the paper's section 4.2 and Appendix A, Table 2).

Read top to bottom: the hyperparameters (``Config``, the paper's values as defaults, and the
``cpu`` recipe's overrides), the networks (CURL's pixel encoder, the actor, the twin critic, the
bilinear contrastive head), then one ``update`` of the agent. The training loop (environment,
replay, checkpoints, logging) is in ``train.py``.

Following CURL (Srinivas et al. 2020, github.com/MishaLaskin/curl): the critic owns the encoder
and trains it with the TD loss and the contrastive loss; the actor shares its conv layers but
never moves them (their output is detached); the key encoder of equation 3 is the critic target's
encoder, a momentum copy updated with ``encoder_tau``. The mask features and head angles are
concatenated after the encoder (section 4.2).
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .replay import Batch, random_crop

MASK_DIM = 29  # [xc, yc, r, alpha, 5x5 mask]
HEAD_DIM = 2  # [tilt, pan]
ACTION_DIM = 5  # [dx, dy, dyaw, dtilt, dpan]


@dataclass
class Config:
    """Every knob of a recipe. Defaults are the paper's Table 2 (``--recipe paper``)."""

    image_size: int = 100
    """Side of the rendered depth frame (Table 2: 100x100)."""
    pool: int = 1
    """Average-pool each frame by this factor before storing it (1 = keep full resolution)."""
    crop_size: int = 84
    """Random crop for training, centre crop for acting (Table 2: random crop 84x84)."""
    history: int = 5
    """Depth frames in an observation, newest first (Table 2: image history 5)."""
    train_homes: int = 50
    """Procedural homes ``0..train_homes-1`` to train in, all kept in memory (the paper used one
    home; ``eval --split train`` uses the same seeds, ``held-out`` seeds from 1000)."""
    total_steps: int = 750_000
    """Environment steps of training (Table 2: 0.75 M)."""
    buffer_size: int = 100_000
    """Replay capacity in steps; each frame is stored once, as uint8 (Table 2: 100,000)."""
    gamma: float = 0.99
    """Discount rate (Table 2)."""
    batch_size: int = 32
    """Transitions per update (Table 2)."""
    learning_starts: int = 1000
    """Uniform random actions for this many steps before updates begin (CURL's init_steps)."""
    update_every: int = 1
    """Environment steps between updates (1 = one update per step, as CURL)."""
    init_alpha: float = 0.1
    """Initial SAC temperature (Table 2)."""
    alpha_lr: float = 1e-4
    """Temperature learning rate (Table 2)."""
    alpha_betas: tuple[float, float] = (0.5, 0.999)
    """Temperature Adam betas (Table 2)."""
    actor_lr: float = 1e-3
    """Actor learning rate (Table 2)."""
    actor_betas: tuple[float, float] = (0.9, 0.999)
    """Actor Adam betas (Table 2)."""
    critic_lr: float = 1e-3
    """Critic learning rate; also moves the encoder through the TD loss (Table 2)."""
    critic_betas: tuple[float, float] = (0.9, 0.999)
    """Critic Adam betas (Table 2)."""
    hidden_layers: int = 4
    """Linear layers in the actor and in each Q head: 3 hidden of ``hidden_dim`` + output (Table 2: 4;
    section 4.2: 3 fully connected layers of 1024)."""
    hidden_dim: int = 1024
    """Width of the hidden layers (Table 2: 1024), ReLU activations."""
    critic_tau: float = 0.01
    """Polyak rate of the target Q heads (Table 2)."""
    encoder_tau: float = 0.05
    """Polyak rate of the target (key) encoder (Table 2)."""
    encoder_lr: float = 1e-3
    """Learning rate of the contrastive loss on the encoder and W (Table 2)."""
    conv_layers: int = 4
    """3x3 conv layers in the encoder, the first with stride 2 (Table 2: 4)."""
    conv_filters: int = 32
    """Filters per conv layer (Table 2: 32)."""
    latent_dim: int = 128
    """Encoder output after fc, LayerNorm and tanh (Table 2: 128)."""
    actor_update_every: int = 2
    """Updates between actor and temperature steps (CURL's default; Table 2 is silent)."""
    target_update_every: int = 2
    """Updates between target-network moves (CURL's default; Table 2 is silent)."""
    curl_weight: float = 1.0
    """Scale of the contrastive loss; 0 turns CURL off."""
    log_std_bounds: tuple[float, float] = (-10.0, 2.0)
    """Range of the actor's log standard deviation (CURL's default)."""
    memory_size: int = 0
    """Side in cells of the egocentric map the policy also sees (``memory.py``: what its own
    depth frames and odometry showed); 0 = no memory, the paper's 5-frame policy."""
    memory_cell: float = 0.3
    """Cell size of that map in metres (64 cells of 0.3 m reach 9.6 m each way: a whole home)."""
    memory_planner: bool = False
    """Append ``memory.PLANNER`` to the memory's vector: the direction of the shortest path over
    the map to the target once seen, to the best frontier before."""
    previous_action: bool = False
    """Append the previous action (zeros at an episode's first step) to the features."""
    demo_episodes: int = 0
    """Episodes of the ``frontier`` searcher put in a demonstration buffer before training."""
    demo_fraction: float = 0.0
    """Share of each batch drawn from the demonstrations."""
    bc_pretrain_updates: int = 0
    """Behaviour-cloning updates of actor and encoder on the demonstrations before SAC (per
    DAgger round, and once more after the last)."""
    teacher: str = "frontier"
    """The searcher imitated: ``frontier`` (the baseline as it is), ``frontier-simple`` (no head
    scan while walking, no side-steps), ``frontier-smooth`` (that, re-planned every step, its
    walking speed falling smoothly with the heading error) or ``planner`` (acts from the
    student's own memory, ``planner_teacher.py``: the one that clones; docs/learning.md)."""
    dagger_rounds: int = 0
    """DAgger rounds after the first behaviour cloning: the student drives (the teacher's action
    is executed with probability ``dagger_beta ** round``), the teacher labels every step."""
    dagger_episodes: int = 0
    """Episodes per DAgger round."""
    dagger_beta: float = 0.5
    """Per-round decay of the probability of executing the teacher's action."""
    actor_warmup_updates: int = 0
    """SAC updates at the start that train only the critic (and CURL), the actor held: a cloned
    actor is not fine-tuned against a critic that has not learnt yet."""
    bc_weight: float = 0.0
    """Weight of the behaviour-cloning term (squared error to the demo action) in the actor loss."""
    eval_every: int = 10_000
    """Environment steps between evaluations (deterministic, fixed scenarios)."""
    eval_episodes: int = 10
    """Episodes per evaluation during training."""
    checkpoint_every: int = 10_000
    """Environment steps between checkpoints (taken at the next episode end)."""
    log_every: int = 1000
    """Environment steps between TensorBoard scalars."""

    @property
    def frame_size(self) -> int:
        """Side of a stored frame: ``image_size // pool``."""
        return self.image_size // self.pool

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> Config:
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown recipe fields {sorted(unknown)}; known: {sorted(known)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return cls(**values)


def paper() -> Config:
    """The paper's recipe, Table 2 exactly (about 86 h on 2 CPU cores, about an hour on a GPU)."""
    return Config()


def cpu() -> Config:
    """The CPU recipe: imitation of a classical searcher by a policy with a memory, sized to
    train on two cores in well under two hours.

    The policy sees what the paper's sees (5 depth frames, the mask features, the head angles)
    and, in addition, an egocentric map of what its own frames showed (``memory.py``: 64 cells
    of 0.3 m around it, with a vector for the last target estimate, a blocked-move flag and the
    planner's hint: where the shortest path over its own map leads) and its previous action.
    Frames are rendered at the camera contract's 84x84 and pooled to 42x42 (crop 38); the heads
    are 2 hidden layers of 256, the encoders 3 conv layers each, latent 128, batch 128.
    It learns by DAgger from the ``planner`` searcher (``planner_teacher.py``: it acts from the
    same memory, so its labels are a function of what the student sees): 200 demonstrations,
    behaviour cloning, then 3 rounds of 100 episodes that the student drives more and more (the
    teacher's action executed with probability 0.5, 0.25, 0.125), every step labelled by the
    teacher, 2,500 cloning updates after each (the same recipe with the ``frontier-simple`` teacher
    reached 44% and 62%: docs/history/cpu-recipe-sessions-1-4.md). SAC fine-tuning after it is off
    (``total_steps=0``): in our runs it did not improve the cloned policy; ``--steps N`` turns
    it on (demonstrations mixed into each batch, a cloning term in the actor loss, the critic
    warmed up first). docs/learning.md has every run.
    """
    return Config(
        image_size=84,
        pool=2,
        crop_size=38,
        total_steps=0,
        buffer_size=100_000,
        batch_size=128,
        learning_starts=0,
        update_every=1,
        hidden_layers=3,
        hidden_dim=256,
        conv_layers=3,
        conv_filters=16,
        latent_dim=128,
        curl_weight=1.0,
        memory_size=64,
        memory_cell=0.3,
        memory_planner=True,
        previous_action=True,
        demo_episodes=200,
        demo_fraction=0.25,
        bc_pretrain_updates=2500,
        teacher="planner",
        dagger_rounds=3,
        dagger_episodes=100,
        dagger_beta=0.5,
        bc_weight=0.5,
        actor_warmup_updates=5000,
        eval_every=10_000,
        eval_episodes=20,
    )


RECIPES = {"paper": paper, "cpu": cpu}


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
