"""Typed configs of the learned baselines (no torch import): the `rl` section (observation, network, PPO,
the rows' auxiliary tasks and NavThinker's dynamics model) and the `train_rl` section (stage 05's run).

Base values are the released methods' hyperparameters where they apply (docs/method.md, "Learned
baselines"); the profiles in params.yaml scale them to the machine.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.schema import check_bounds

ROWS = ("ppo_pointnav", "falcon", "navthinker")


@dataclass(frozen=True)
class RLConfig:
    """The learned baselines' observation, network and PPO.

    Observation: depth_rays rays of one horizontal depth row over the camera's field of view (sim.camera.hfov_deg),
    clipped to depth_max_m and divided by it; the last frame_stack scans; the point goal (distance / depth_max_m,
    cos and sin of its bearing from the robot's pose); the previous action. Network: a 1-D convolutional
    depth encoder, the goal through a Linear(3 -> 32), a 32-d previous-action embedding, `layers` fully
    connected layers of `hidden` (the core), actor and critic heads on the core's output.
    PPO: rollout_steps per env per update, `epochs` passes over `minibatches` minibatches, Adam at lr, clip, entropy
    and value coefficients, gradient-norm clip, gamma, GAE lambda.
    Falcon's auxiliary heads (count, current positions and next aux_future_points path points of up to
    aux_humans humans, robot frame) each weigh aux_weight x sigmoid of its standardised loss.
    NavThinker's dynamics model: a recurrent latent model (deterministic GRU state dyn_deter, Gaussian latent
    dyn_stoch) trained from a replay buffer of dyn_buffer transitions per row once dyn_warmup are in it,
    dyn_batches batches of dyn_batch sequences of dyn_seq steps per PPO update, Adam at dyn_lr, losses on the
    next depth scan, the humans' next positions, the reward and the KL (free bits dyn_free_nats).
    deterministic: evaluation takes the most likely action (false: samples, seeded per episode, as
    habitat-baselines evaluates by default)."""

    depth_rays: int = field(default=64, metadata={"min": 8, "max": 1024})
    depth_max_m: float = field(default=10.0, metadata={"min": 1.0, "max": 100.0})
    frame_stack: int = field(default=4, metadata={"min": 1, "max": 32})
    hidden: int = field(default=512, metadata={"min": 16, "max": 4096})
    layers: int = field(default=2, metadata={"min": 1, "max": 8})
    rollout_steps: int = field(default=128, metadata={"min": 4, "max": 100000})
    epochs: int = field(default=2, metadata={"min": 1, "max": 100})
    minibatches: int = field(default=2, metadata={"min": 1, "max": 1024})
    lr: float = field(default=2.5e-4, metadata={"min": 1e-7, "max": 1.0})
    clip: float = field(default=0.2, metadata={"min": 0.0, "max": 1.0})
    entropy_coef: float = field(default=0.01, metadata={"min": 0.0, "max": 1.0})
    value_coef: float = field(default=0.5, metadata={"min": 0.0, "max": 10.0})
    max_grad_norm: float = field(default=0.2, metadata={"min": 0.01, "max": 100.0})
    gamma: float = field(default=0.99, metadata={"min": 0.0, "max": 1.0})
    gae_lambda: float = field(default=0.95, metadata={"min": 0.0, "max": 1.0})
    aux_weight: float = field(default=0.1, metadata={"min": 0.0, "max": 10.0})
    aux_humans: int = field(default=6, metadata={"min": 1, "max": 32})
    aux_future_points: int = field(default=4, metadata={"min": 1, "max": 16})
    dyn_deter: int = field(default=200, metadata={"min": 8, "max": 4096})
    dyn_stoch: int = field(default=32, metadata={"min": 2, "max": 1024})
    dyn_buffer: int = field(default=20000, metadata={"min": 100, "max": 10000000})
    dyn_warmup: int = field(default=5000, metadata={"min": 0, "max": 10000000})
    dyn_batches: int = field(default=15, metadata={"min": 1, "max": 1000})
    dyn_batch: int = field(default=16, metadata={"min": 1, "max": 4096})
    dyn_seq: int = field(default=50, metadata={"min": 2, "max": 1000})
    dyn_lr: float = field(default=3e-4, metadata={"min": 1e-7, "max": 1.0})
    dyn_depth_weight: float = field(default=0.05, metadata={"min": 0.0, "max": 100.0})
    dyn_humans_weight: float = field(default=1.0, metadata={"min": 0.0, "max": 100.0})
    dyn_reward_weight: float = field(default=1.0, metadata={"min": 0.0, "max": 100.0})
    dyn_kl_weight: float = field(default=0.1, metadata={"min": 0.0, "max": 100.0})
    dyn_free_nats: float = field(default=1.0, metadata={"min": 0.0, "max": 100.0})
    deterministic: bool = False

    def __post_init__(self):
        check_bounds(self)
        if self.dyn_warmup > self.dyn_buffer:
            raise ValueError(f"RLConfig.dyn_warmup ({self.dyn_warmup}) must not exceed dyn_buffer ({self.dyn_buffer})")


@dataclass(frozen=True)
class TrainRLConfig:
    """Stage 05 (train_rl): which rows, how long, how parallel.

    rows: the learned baselines to train (socialwm.rl.config.ROWS); total_steps: env steps per row; envs: in-process
    envs per row stepped in lockstep; scenes: the home family's training scenes 0..scenes-1 (0 = collect.train_scenes,
    the pool stage 01 collects from); seed: each row's seed (the row's index is mixed in); workers: rows trained at
    once, one process each (0 = every row at once); num_threads: torch threads per row process (one: the loop is
    bound by the env's Python, a second thread only contends for the core another row uses); max_train_minutes:
    wall-clock cap per row (0 = none; a capped row is kept, marked truncated); checkpoint_every: updates between
    resumable checkpoints; progress: a log line every this many updates (0 = none)."""

    rows: tuple[str, ...] = field(default=ROWS)
    total_steps: int = field(default=15_000_000, metadata={"min": 1, "max": 10**10})
    envs: int = field(default=8, metadata={"min": 1, "max": 1024})
    scenes: int = field(default=0, metadata={"min": 0, "max": 100000})
    seed: int = field(default=0, metadata={"min": 0})
    workers: int = field(default=0, metadata={"min": 0, "max": 64})
    num_threads: int = field(default=1, metadata={"min": 1, "max": 256})
    max_train_minutes: float = field(default=0.0, metadata={"min": 0.0})
    checkpoint_every: int = field(default=20, metadata={"min": 1})
    progress: int = field(default=10, metadata={"min": 0})

    def __post_init__(self):
        check_bounds(self)
        for r in self.rows:
            if r not in ROWS:
                raise ValueError(f"TrainRLConfig.rows: unknown row {r!r} (choose from {', '.join(ROWS)})")
        if len(set(self.rows)) != len(self.rows):
            raise ValueError("TrainRLConfig.rows must name each row once")
