"""SAC + CURL's hyperparameters: :class:`Config` (the paper's Table 2 as defaults) and the recipes.

``paper()`` is the paper's recipe, ``cpu()`` the one that trains on two cores; ``RECIPES`` names
them for ``egoseek train --recipe``. Apart from the networks and the update (``sac_curl``) so
that the settings read on their own, and a checkpoint's ``config`` dict maps back to them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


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
    max_steps: int = 100
    """Steps before an episode is truncated, in training and in its evaluations (T_max, section
    4.1: 100, as in ``egoseek eval``)."""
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
    refresh_every: int = 100
    """With ``train --workers N`` (actor-learner, ``actor_learner.py``): learner updates between
    sending new actor weights to the rollout actors; each episode starts with the newest sent
    (100: about one episode's updates at ``update_every`` 1, so an actor acts with weights at
    most about two episodes old)."""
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
