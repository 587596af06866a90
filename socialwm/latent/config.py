"""Typed config of the latent-representation ablation (paper section "Effect of Latent
Representation", table "latent representation ablation").

One dataclass, three groups of fields: the end-to-end LeWM encoders trained from pixels
(`lewm_*`, architecture and schedule), the pose-decodability probe (`probe_*`) and the latent
goal ranking (`goal_*`). Bounds live in ``field(metadata=...)`` so the params loader validates
YAML generically; ``__post_init__`` re-checks them and the cross-field rules.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from socialwm.schema import check_bounds
from socialwm.training_config import TrainingConfig

LEWM_VARIANTS = ("cls", "patch")
PAIR_FEATURES = ("concat", "diff", "concat_diff")
CANDIDATE_SOURCES = ("scene", "episode")
# the fields that define a LeWM model and its training (its checkpoints' fingerprint)
LEWM_FIELDS = ("image_size", "patch_size", "dim", "depth", "heads", "mlp_ratio", "latent_dim", "projector_hidden",
               "tokens", "predictor_depth", "predictor_heads", "history_len", "action", "epochs",
               "windows_per_epoch", "batch_size", "lr", "weight_decay", "warmup_frac", "min_lr_frac", "grad_clip",
               "lambda_sig", "sigreg_projections", "sigreg_knots", "sigreg_t_max", "max_train_episodes",
               "val_windows", "seed")


@dataclass(frozen=True)
class LatentAblationConfig(TrainingConfig):
    """The `latent` ablation: LeWM-CLS / LeWM-Patch trained here, frozen encoders from the cache.
    The schedule's shared fields: `socialwm.training_config.TrainingConfig`.

    LeWM (end-to-end JEPA, trained from pixels; one model per entry of lewm_variants):
      image_size: side S the collected frames are resized to; patch_size: ViT patch side (S must be
      a multiple); dim / depth / heads / mlp_ratio: the ViT; latent_dim: D of the projected
      embedding (LeWM: an MLP projector with BatchNorm after the ViT); tokens: M pooled patch
      tokens of the 'patch' readout (a square number dividing the patch grid); predictor_depth /
      predictor_heads: the action-conditioned predictor (AdaLN-zero transformer, causal over
      history_len frames, teacher-forced: it predicts the embedding of frame t+1 from frames <= t
      and their actions); action: which action conditions it ('nominal' = the command, as the
      world model; 'realized' = the executed pose change).
      Schedule: epochs of windows_per_epoch windows (history_len + 1 consecutive frames; 0 = every
      train window once, in full batches); loss = MSE(pred, next embedding) + lambda_sig * SIGReg
      over every frame's embedding (sigreg_projections random directions, knots on [0, sigreg_t_max]).
      max_train_episodes: train episodes decoded into RAM (0 = all; frames are S x S x 3 uint8);
      max_train_minutes applies per variant.
    Pose probe (the same pairs for every representation):
      pair_gaps: frame offsets g of the pairs (i, i+g) inside one episode; probe_train_pairs from
      the train split fit the probe, probe_val_pairs from the val split (disjoint scenes) score it;
      pair_features: 'concat' [z_i, z_j] (the paper: "takes the latent features of two frames"),
      'diff' z_j - z_i, or 'concat_diff'; ridge regression on standardised features, alpha per
      motion component chosen from ridge_alphas by cv_folds-fold cross-validation whose folds hold
      out whole train scenes. probe_kernel 'linear' = plain ridge; 'rbf' = kernel ridge with a
      Gaussian kernel (bandwidth from the median pairwise distance): a nonlinear probe that can
      read the interaction of the two frames (a linear map of [z_i, z_j] cannot compare them).
    Goal ranking (the same goals and candidates for every representation):
      goals: goal frames sampled from the val split; goal_candidates per goal; candidate_source
      'episode' = frames of the goal's own episode at least candidate_min_gap steps away (the
      goal and its near-duplicate neighbours excluded; min_gap 3 puts the oracle candidate
      ~0.27 m from the goal on the default data, the paper's Err@Min - Regret is 0.24 m),
      'scene' = frames of the goal's scene from other val episodes (another time, other humans:
      a harder test).
      Cost = -cosine similarity of flattened latents (the planner's image-goal cost).
    bootstrap: resamples of the 95% intervals. dinov2_image_size: input side of the DINOv2 rows
    (multiple of 14; they run only when the encoder config's checkpoint file exists).
    encode_batch_size: frames per batch when encoding probe frames.
    """

    # ---- LeWM encoders (architecture) ----
    lewm_variants: tuple[str, ...] = field(default=LEWM_VARIANTS)
    image_size: int = field(default=224, metadata={"min": 16, "max": 1024})
    patch_size: int = field(default=14, metadata={"min": 2, "max": 64})
    dim: int = field(default=192, metadata={"min": 8, "max": 2048})
    depth: int = field(default=12, metadata={"min": 1, "max": 48})
    heads: int = field(default=3, metadata={"min": 1, "max": 64})
    mlp_ratio: float = field(default=4.0, metadata={"min": 1.0, "max": 8.0})
    latent_dim: int = field(default=192, metadata={"min": 4, "max": 2048})
    projector_hidden: int = field(default=2048, metadata={"min": 4, "max": 16384})
    tokens: int = field(default=16, metadata={"min": 1, "max": 1024})
    predictor_depth: int = field(default=6, metadata={"min": 1, "max": 48})
    predictor_heads: int = field(default=16, metadata={"min": 1, "max": 64})
    history_len: int = field(default=3, metadata={"min": 1, "max": 32})
    action: str = field(default="nominal", metadata={"choices": ["nominal", "realized"]})
    # ---- LeWM schedule ----
    epochs: int = field(default=10, metadata={"min": 1, "max": 10000})
    batch_size: int = field(default=128, metadata={"min": 2, "max": 65536})
    lr: float = field(default=5e-4, metadata={"min": 1e-7, "max": 1.0})
    weight_decay: float = field(default=1e-3, metadata={"min": 0.0, "max": 10.0})
    lambda_sig: float = field(default=0.09, metadata={"min": 0.0, "max": 1000.0})
    sigreg_projections: int = field(default=1024, metadata={"min": 1, "max": 65536})
    sigreg_knots: int = field(default=17, metadata={"min": 3, "max": 257})
    sigreg_t_max: float = field(default=3.0, metadata={"min": 0.1, "max": 20.0})
    max_train_episodes: int = field(default=0, metadata={"min": 0})
    val_windows: int = field(default=1000, metadata={"min": 0})
    # ---- pose probe ----
    pair_gaps: tuple[int, ...] = field(default=(1, 2, 4))
    probe_train_pairs: int = field(default=4000, metadata={"min": 10})
    probe_val_pairs: int = field(default=2000, metadata={"min": 10})
    pair_features: str = field(default="concat", metadata={"choices": list(PAIR_FEATURES)})
    probe_kernel: str = field(default="rbf", metadata={"choices": ["linear", "rbf"]})
    ridge_alphas: tuple[float, ...] = field(default=(1e-3, 1e-2, 1e-1, 1.0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7))
    cv_folds: int = field(default=5, metadata={"min": 2, "max": 50})
    # ---- goal ranking ----
    goals: int = field(default=300, metadata={"min": 1})
    goal_candidates: int = field(default=32, metadata={"min": 2, "max": 100000})
    candidate_source: str = field(default="episode", metadata={"choices": list(CANDIDATE_SOURCES)})
    candidate_min_gap: int = field(default=3, metadata={"min": 1})
    # ---- shared ----
    bootstrap: int = field(default=1000, metadata={"min": 10, "max": 100000})
    dinov2_image_size: int = field(default=224, metadata={"min": 14, "max": 1024})
    encode_batch_size: int = field(default=64, metadata={"min": 1, "max": 4096})

    def __post_init__(self):
        check_bounds(self)
        name = type(self).__name__
        for v in self.lewm_variants:
            if v not in LEWM_VARIANTS:
                raise ValueError(f"{name}.lewm_variants: unknown variant {v!r} "
                                 f"(choose from {', '.join(LEWM_VARIANTS)})")
        if len(set(self.lewm_variants)) != len(self.lewm_variants):
            raise ValueError(f"{name}.lewm_variants lists a variant twice")
        if self.image_size % self.patch_size:
            raise ValueError(f"{name}.image_size={self.image_size} must be a multiple of patch_size={self.patch_size}")
        grid, g = self.image_size // self.patch_size, math.isqrt(self.tokens)
        if g * g != self.tokens or grid % g:
            raise ValueError(f"{name}.tokens={self.tokens}: must be a square g*g with g dividing the patch grid "
                             f"side {grid} (image_size / patch_size)")
        if self.dim % self.heads:
            raise ValueError(f"{name}.dim={self.dim} must be a multiple of heads={self.heads}")
        if self.latent_dim % self.predictor_heads:
            raise ValueError(f"{name}.latent_dim={self.latent_dim} must be a multiple of "
                             f"predictor_heads={self.predictor_heads}")
        if not self.pair_gaps or any(int(g) < 1 for g in self.pair_gaps):
            raise ValueError(f"{name}.pair_gaps={self.pair_gaps!r}: need at least one frame offset >= 1")
        if not self.ridge_alphas or any(a <= 0 for a in self.ridge_alphas):
            raise ValueError(f"{name}.ridge_alphas={self.ridge_alphas!r}: need at least one alpha > 0")
        if self.dinov2_image_size % 14:
            raise ValueError(f"{name}.dinov2_image_size={self.dinov2_image_size} must be a multiple of 14")

    @property
    def grid(self) -> int:
        """Side of the ViT patch grid."""
        return self.image_size // self.patch_size
