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
from socialwm.training_config import TrainingConfig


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
class TrainCVAEConfig(TrainingConfig):
    """Stage 04: training of the CVAE on the frozen social_wm latents, and its evaluation (the shared
    fields: `socialwm.training_config.TrainingConfig`).

    A sample is a context: a current frame t whose H following nominal actions were all executed,
    with the T-1 actions before it as history (zero-padded, flagged invalid, before the episode start).
    beta: KL weight of eq. cvae (loss = sum over the chunk's H x 3 elements of |a - a_hat| in
    normalised action units + beta * KL in nats); beta_warmup_frac: beta ramps linearly from 0 over
    that fraction of the training steps (0 = constant). The val_windows held-out contexts also serve
    the final evaluation; eval_k: candidates drawn per context for the diversity / best-of-K numbers
    (paper K = 8).
    """

    epochs: int = field(default=20, metadata={"min": 1, "max": 10000})
    batch_size: int = field(default=256, metadata={"min": 1, "max": 65536})
    lr: float = field(default=1e-3, metadata={"min": 1e-7, "max": 1.0})
    weight_decay: float = field(default=0.01, metadata={"min": 0.0, "max": 10.0})
    beta: float = field(default=0.2, metadata={"min": 0.0, "max": 1000.0})
    beta_warmup_frac: float = field(default=0.0, metadata={"min": 0.0, "max": 1.0})
    eval_k: int = field(default=8, metadata={"min": 2, "max": 1024})
