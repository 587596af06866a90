"""Typed configs of the Diffusion Policy trajectory proposer (architecture) and of its training.

Per-field bounds live in ``field(metadata=...)`` (``min``/``max``/``choices``), as in
``socialwm.cvae.config``: the params loader validates YAML generically and ``__post_init__``
re-checks a config built directly in Python (plus the cross-field rules).

As for the CVAE, the chunk length H and the action-history length T-1 are the world model's
(``world_model.horizon_len`` and ``history_len - 1``), taken when the model is built.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.schema import check_bounds
from socialwm.training_config import TrainingConfig

BETA_SCHEDULES = ("squaredcos", "linear")
PREDICTIONS = ("epsilon", "sample")


@dataclass(frozen=True)
class DiffusionConfig:
    """Diffusion Policy (Chi et al. 2023) over H-step action chunks: a 1-D conditional UNet denoiser.

    channels: the UNet's widths per level, e.g. (64, 128): two residual blocks per level and a
    stride-2 down-/up-sampling between levels (H is right-padded to a multiple of
    2^(levels-1), so any H >= 1 works); kernel_size: temporal kernel of the convolutions (odd);
    n_groups: GroupNorm groups (must divide every width); cond_dim / cond_layers: the condition
    encoder (layer-normalised flattened z_t + action history, as the CVAE's) -> MLP of cond_layers
    hidden layers of width cond_dim; time_emb_dim: sinusoidal diffusion-step embedding width.
    train_steps: diffusion steps T of the noise schedule; beta_schedule: 'squaredcos' (Nichol &
    Dhariwal's cosine, Diffusion Policy's choice) or 'linear' (DDPM's, scaled to T); prediction: the
    network predicts the noise ('epsilon', the paper's) or the clean chunk ('sample');
    inference_steps: deterministic DDIM (eta = 0) steps at sampling time; clip_sample: clip the
    predicted clean chunk to [-1, 1] (the normalised action bounds) at every DDIM step.
    """

    channels: tuple[int, ...] = (64, 128)
    kernel_size: int = field(default=5, metadata={"min": 1, "max": 31})
    n_groups: int = field(default=8, metadata={"min": 1, "max": 256})
    cond_dim: int = field(default=256, metadata={"min": 8, "max": 8192})
    cond_layers: int = field(default=2, metadata={"min": 1, "max": 16})
    time_emb_dim: int = field(default=64, metadata={"min": 4, "max": 4096})
    train_steps: int = field(default=100, metadata={"min": 2, "max": 10000})
    beta_schedule: str = field(default="squaredcos", metadata={"choices": list(BETA_SCHEDULES)})
    prediction: str = field(default="epsilon", metadata={"choices": list(PREDICTIONS)})
    inference_steps: int = field(default=10, metadata={"min": 1, "max": 10000})
    clip_sample: bool = True

    def __post_init__(self):
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))  # YAML lists, Python lists
        check_bounds(self)
        if not self.channels or any(c < 1 for c in self.channels) or len(self.channels) > 6:
            raise ValueError(f"DiffusionConfig.channels={self.channels}: 1 to 6 positive widths, e.g. (64, 128)")
        if any(c % self.n_groups for c in self.channels):
            raise ValueError(f"DiffusionConfig.n_groups={self.n_groups}: "
                             f"must divide every width of channels={self.channels}")
        if self.kernel_size % 2 == 0:
            raise ValueError(f"DiffusionConfig.kernel_size={self.kernel_size}: must be odd (same-length convolutions)")
        if self.time_emb_dim % 2:
            raise ValueError(f"DiffusionConfig.time_emb_dim={self.time_emb_dim}: must be even (sin + cos halves)")
        if self.inference_steps > self.train_steps:
            raise ValueError(f"DiffusionConfig.inference_steps={self.inference_steps}: "
                             f"must be <= train_steps={self.train_steps}")


@dataclass(frozen=True)
class TrainDiffusionConfig(TrainingConfig):
    """Training of the Diffusion Policy on the frozen social_wm latents, and its evaluation.

    The CVAE's contexts, fields and meanings (`socialwm.cvae.config.TrainCVAEConfig`) without its
    beta. Loss: mean squared error of the predicted noise (or clean chunk) in normalised action
    units, timesteps uniform in [0, T).
    """

    epochs: int = field(default=20, metadata={"min": 1, "max": 10000})
    batch_size: int = field(default=256, metadata={"min": 1, "max": 65536})
    lr: float = field(default=1e-3, metadata={"min": 1e-7, "max": 1.0})
    weight_decay: float = field(default=1e-4, metadata={"min": 0.0, "max": 10.0})
    eval_k: int = field(default=8, metadata={"min": 2, "max": 1024})
