"""Typed configs of the CVAE trajectory proposer (architecture) and of stage 04 (training).

Per-field bounds live in ``field(metadata=...)`` (``min``/``max``/``choices``), as in
``socialwm.wm.config``: the params loader validates YAML generically and ``__post_init__``
re-checks a config built directly in Python.

The chunk length H and the action-history length T-1 are *not* fields here: they are the world
model's (``world_model.horizon_len`` and ``history_len - 1``), taken when the CVAE is built, so the
proposer always emits chunks of exactly the length the world model imagines and the planner scores.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.schema import check_bounds


@dataclass(frozen=True)
class CVAEConfig:
    """The CVAE G_theta (paper eq. gen / eq. cvae) over H-step action chunks.

    latent_dim: size of the stochastic latent u (prior N(0, I));
    hidden / layers: width and number of hidden layers of the condition, encoder and decoder MLPs
    (the condition MLP reads the flattened M x D current latent and the action history);
    dropout: in the MLPs (training only).
    """

    latent_dim: int = field(default=16, metadata={"min": 1, "max": 1024})
    hidden: int = field(default=512, metadata={"min": 8, "max": 8192})
    layers: int = field(default=3, metadata={"min": 1, "max": 16})
    dropout: float = field(default=0.0, metadata={"min": 0.0, "max": 0.5})

    def __post_init__(self):
        check_bounds(self)


@dataclass(frozen=True)
class TrainCVAEConfig:
    """Stage 04: training schedule of the CVAE on the frozen social_wm latents, and its evaluation.

    An epoch is `windows_per_epoch` contexts drawn from the train split (0 = every context once);
    a context is a current frame t whose H following nominal actions were all executed, with the
    T-1 actions before it as history (zero-padded, flagged invalid, before the episode start).
    beta: KL weight of eq. cvae (loss = sum over the chunk's H x 3 elements of |a - a_hat| in
    normalised action units + beta * KL in nats); beta_warmup_frac: beta ramps linearly from 0 over
    that fraction of the training steps (0 = constant). val_windows: held-out contexts scored each
    epoch and used for the final evaluation (0 = all); eval_k: candidates drawn per context for the
    diversity / best-of-K numbers (paper K = 8). max_train_minutes: safety cap; when reached, training
    stops after the running epoch, the model is saved and history.json says `truncated`.
    device 'auto' = CUDA when present.
    """

    epochs: int = field(default=20, metadata={"min": 1, "max": 10000})
    windows_per_epoch: int = field(default=0, metadata={"min": 0})
    batch_size: int = field(default=256, metadata={"min": 1, "max": 65536})
    lr: float = field(default=1e-3, metadata={"min": 1e-7, "max": 1.0})
    weight_decay: float = field(default=0.01, metadata={"min": 0.0, "max": 10.0})
    warmup_frac: float = field(default=0.05, metadata={"min": 0.0, "max": 0.9})
    min_lr_frac: float = field(default=0.05, metadata={"min": 0.0, "max": 1.0})
    grad_clip: float = field(default=1.0, metadata={"min": 0.0, "max": 1000.0})  # 0 = off
    beta: float = field(default=0.2, metadata={"min": 0.0, "max": 1000.0})
    beta_warmup_frac: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    val_windows: int = field(default=2000, metadata={"min": 0})
    eval_k: int = field(default=8, metadata={"min": 2, "max": 1024})
    seed: int = field(default=0, metadata={"min": 0})
    num_threads: int = field(default=0, metadata={"min": 0, "max": 256})  # 0 = torch's default
    device: str = field(default="auto", metadata={"choices": ["auto", "cpu", "cuda"]})
    max_train_minutes: float = field(default=0.0, metadata={"min": 0.0})  # 0 = no cap
    progress: bool = True

    def __post_init__(self):
        check_bounds(self)
