"""Typed configs of the world model (architecture) and of stage 03 (training + diagnostic).

Per-field bounds live in ``field(metadata=...)`` (``min``/``max``/``choices``) so the params
loader validates YAML generically; ``__post_init__`` re-checks them so a config built directly
in Python is validated the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from socialwm.schema import check_bounds
from socialwm.training_config import TrainingConfig

VARIANTS = ("latent_wm", "social_wm")


@dataclass(frozen=True)
class WorldModelConfig:
    """Latent world model (paper section 3.3-3.4).

    tokens: M latent tokens per frame (a square number; the cached M_c encoder tokens are
    average-pooled on their grid to M when M < M_c); dim: D of each latent token;
    layers / heads / mlp_ratio / dropout: the predictor transformer;
    history_len: T frames of context; horizon_len: H open-loop steps (training and rollout);
    conditioning: how nominal actions enter the predictor ('adaln_zero' as LeWM, 'concat' as DINO-WM);
    action_dim_emb: width of the action embedding; id_hidden: width of the inverse-dynamics head;
    id_token_dim: per-token width of the ID head before it flattens the M tokens.
    """

    tokens: int = field(default=16, metadata={"min": 1, "max": 256})
    dim: int = field(default=384, metadata={"min": 8, "max": 2048})
    layers: int = field(default=6, metadata={"min": 1, "max": 48})
    heads: int = field(default=6, metadata={"min": 1, "max": 64})
    mlp_ratio: float = field(default=4.0, metadata={"min": 1.0, "max": 8.0})
    dropout: float = field(default=0.0, metadata={"min": 0.0, "max": 0.5})
    history_len: int = field(default=8, metadata={"min": 1, "max": 64})
    horizon_len: int = field(default=8, metadata={"min": 1, "max": 64})
    conditioning: str = field(default="adaln_zero", metadata={"choices": ["adaln_zero", "concat"]})
    action_emb_dim: int = field(default=64, metadata={"min": 4, "max": 1024})
    id_hidden: int = field(default=256, metadata={"min": 8, "max": 4096})
    id_token_dim: int = field(default=32, metadata={"min": 2, "max": 1024})

    def __post_init__(self):
        check_bounds(self)
        if self.dim % self.heads != 0:
            raise ValueError(f"WorldModelConfig.dim={self.dim} must be a multiple of heads={self.heads}")
        if math.isqrt(self.tokens) ** 2 != self.tokens:
            raise ValueError(f"WorldModelConfig.tokens={self.tokens}: must be a square number (1, 4, 9, 16, ...)")


@dataclass(frozen=True)
class TrainWMConfig(TrainingConfig):
    """Stage 03: training schedule, loss weights and the residual diagnostic (the shared fields:
    `socialwm.training_config.TrainingConfig`).

    variants: which models to train ('latent_wm' = no ID loss into the trunk, its ID head is a
    stop-gradient probe; 'social_wm' = full objective, eq. 6). pretrain_epochs train the shared
    trunk (L_tf + L_ol + L_sig); joint_epochs then continue each variant with its ID head
    (random init, lr x id_lr_mult). An epoch is `windows_per_epoch` windows drawn from the train
    split (0 = every window once). lambda_*: loss weights of eq. 6; lambda_id_imagined weighs an
    extra ID NLL on the predictor's own transitions, teacher-forced and along the open-loop chunk,
    labelled with the realized actions: the transitions the planner scores (0 = the paper's objective);
    id_imagined_detach: that term's gradient stops at the imagined latents, so the ID head learns to read
    the predictor's transitions but the predictor is not trained to write the action into them (docs/method.md).
    lambda_act weighs an action-contrastive term (ours; 0 = the paper's objective): the teacher-forced
    predictions with the window's own actions must be nearer the next latents than those with the actions of
    act_negatives other windows of the batch and of act_perturbed noisy copies of its own (Gaussian,
    act_perturb_std in normalised action units, clipped to the bounds): InfoNCE over squared errors, at
    act_temperature times the copy-last error, so that what the model imagines depends on the chunk it is
    given (docs/method.md).
    sigreg_projections: fresh random directions per step; sigreg_knots on [0, sigreg_t_max].
    diag_*: the residual diagnostic (diag_bootstrap: resamples over episodes of its AUROC interval,
    0 = no interval); diag_pedestrian_*: the pedestrian probe on the planner's latents
    (socialwm.wm.pedestrians; epochs 0 = not run; at most diag_pedestrian_frames train frames, 0 = all).
    max_train_minutes applies per phase (pretrain, each variant).
    device 'auto' = CUDA when present (bf16 autocast there).
    """

    variants: tuple[str, ...] = field(default=VARIANTS)
    pretrain_epochs: int = field(default=6, metadata={"min": 0, "max": 10000})
    joint_epochs: int = field(default=4, metadata={"min": 1, "max": 10000})
    id_lr_mult: float = field(default=10.0, metadata={"min": 0.0, "max": 1000.0})
    lambda_tf: float = field(default=1.0, metadata={"min": 0.0, "max": 1000.0})
    lambda_ol: float = field(default=1.0, metadata={"min": 0.0, "max": 1000.0})
    lambda_sig: float = field(default=0.1, metadata={"min": 0.0, "max": 1000.0})
    lambda_id: float = field(default=0.1, metadata={"min": 0.0, "max": 1000.0})
    lambda_id_imagined: float = field(default=0.0, metadata={"min": 0.0, "max": 1000.0})
    id_imagined_detach: bool = False
    lambda_act: float = field(default=0.0, metadata={"min": 0.0, "max": 1000.0})
    act_negatives: int = field(default=4, metadata={"min": 0, "max": 64})
    act_temperature: float = field(default=0.05, metadata={"min": 1e-4, "max": 100.0})
    act_perturbed: int = field(default=0, metadata={"min": 0, "max": 64})
    act_perturb_std: float = field(default=0.5, metadata={"min": 0.0, "max": 10.0})
    sigreg_projections: int = field(default=256, metadata={"min": 1, "max": 65536})
    sigreg_knots: int = field(default=17, metadata={"min": 3, "max": 257})
    sigreg_t_max: float = field(default=3.0, metadata={"min": 0.1, "max": 20.0})
    diag_max_episodes: int = field(default=0, metadata={"min": 0})  # 0 = every held-out episode
    diag_conflict_radius_m: float = field(default=1.5, metadata={"min": 0.1, "max": 20.0})
    diag_bootstrap: int = field(default=500, metadata={"min": 0, "max": 100000})
    diag_pedestrian_epochs: int = field(default=4, metadata={"min": 0, "max": 1000})
    diag_pedestrian_frames: int = field(default=60000, metadata={"min": 0})

    def __post_init__(self):
        check_bounds(self)
        if not self.variants:
            raise ValueError("TrainWMConfig.variants must name at least one of " + ", ".join(VARIANTS))
        if self.lambda_act > 0 and self.act_negatives + self.act_perturbed == 0:
            raise ValueError("train_wm.lambda_act > 0 needs negatives: act_negatives or act_perturbed >= 1")
        for v in self.variants:
            if v not in VARIANTS:
                raise ValueError(f"TrainWMConfig.variants: unknown variant {v!r} (choose from {', '.join(VARIANTS)})")
        if len(set(self.variants)) != len(self.variants):
            raise ValueError("TrainWMConfig.variants lists a variant twice")
