"""LeWM: an end-to-end JEPA world model trained from pixels (the ablation's "LeWM-CLS" / "LeWM-Patch").

As LeWM (Maes et al.): a small ViT encodes each frame; an MLP projector with BatchNorm maps
its readout to the embedding; an action-conditioned predictor (the project's AdaLN-zero causal
transformer, `wm.model.Predictor`) predicts the embedding of frame t+1 from the embeddings and
actions of frames <= t, teacher-forced over a history of T frames. The loss is

    L = MSE(z_hat_{t+1}, z_{t+1}) + lambda_sig * SIGReg(z)

with gradients through both sides of the MSE (no stop-gradient, no EMA target): SIGReg on every
frame's embedding is what keeps it from collapsing. Two readouts, one model each:
  cls    the CLS token -> z (1, D)
  patch  the patch grid adaptively average-pooled to M tokens, each projected -> z (M, D);
         SIGReg sees the flattened (M*D) frame embedding, the vector the probes and the image-goal
         cost use.
Training is one run of `socialwm.training.Trainer` per variant, as every model of the project.
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from socialwm.checkpoints import load_checkpoint, save_checkpoint
from socialwm.encoders.base import IMAGENET_MEAN, IMAGENET_STD
from socialwm.latent.config import LEWM_FIELDS, LatentAblationConfig
from socialwm.latent.frames import PixelWindows
from socialwm.training import Trainer, param_groups, seed_of
from socialwm.wm.config import WorldModelConfig
from socialwm.wm.model import DEFAULT_ACTION_HIGH, DEFAULT_ACTION_LOW, ActionNormalizer, Block, Predictor
from socialwm.wm.sigreg import SIGReg

log = logging.getLogger(__name__)
CHECKPOINT_FORMAT = 1


class ViT(nn.Module):
    """Images (B, 3, S, S) -> (CLS (B, dim), patch grid (B, dim, g, g)), g = S / patch_size."""

    def __init__(self, image_size: int, patch_size: int, dim: int, depth: int, heads: int, mlp_ratio: float):
        super().__init__()
        self.grid = image_size // patch_size
        self.patch_embed = nn.Conv2d(3, dim, kernel_size=patch_size, stride=patch_size)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.randn(1, 1 + self.grid ** 2, dim) * 0.02)
        self.blocks = nn.ModuleList(Block(dim, heads, mlp_ratio, 0.0, adaln=False) for _ in range(depth))
        self.norm = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        b = x.shape[0]
        x = self.patch_embed(x).flatten(2).transpose(1, 2)                      # (B, g*g, dim)
        x = torch.cat([self.cls_token.expand(b, -1, -1), x], dim=1) + self.pos_embed
        for block in self.blocks:
            x = block(x, None)
        x = self.norm(x)
        grid = x[:, 1:].transpose(1, 2).reshape(b, -1, self.grid, self.grid)
        return x[:, 0], grid


class Projector(nn.Module):
    """LeWM's projector: Linear -> BatchNorm1d -> GELU -> Linear, on (..., dim) -> (..., D)."""

    def __init__(self, dim: int, hidden: int, out: int):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.BatchNorm1d(hidden), nn.GELU(), nn.Linear(hidden, out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x.reshape(-1, x.shape[-1])).reshape(*x.shape[:-1], -1)


class LeWM(nn.Module):
    """Encoder (ViT + readout + projector) and action-conditioned predictor of one variant."""

    def __init__(self, cfg: LatentAblationConfig, variant: str, action_low=DEFAULT_ACTION_LOW,
                 action_high=DEFAULT_ACTION_HIGH):
        super().__init__()
        if variant not in ("cls", "patch"):
            raise ValueError(f"LeWM variant must be 'cls' or 'patch', got {variant!r}")
        self.cfg, self.variant = cfg, variant
        self.tokens = 1 if variant == "cls" else cfg.tokens
        self.encoder = ViT(cfg.image_size, cfg.patch_size, cfg.dim, cfg.depth, cfg.heads, cfg.mlp_ratio)
        self.projector = Projector(cfg.dim, cfg.projector_hidden, cfg.latent_dim)
        self.predictor = Predictor(WorldModelConfig(
            tokens=self.tokens, dim=cfg.latent_dim, layers=cfg.predictor_depth, heads=cfg.predictor_heads,
            mlp_ratio=cfg.mlp_ratio, history_len=cfg.history_len, horizon_len=1, conditioning="adaln_zero",
            action_emb_dim=min(1024, max(4, cfg.latent_dim))))
        self.actions = ActionNormalizer(action_low, action_high)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    @property
    def device(self) -> torch.device:
        return self.mean.device

    def preprocess(self, frames) -> torch.Tensor:
        """uint8 RGB (B, H, W, 3) numpy / tensor -> (B, 3, S, S) float, ImageNet-normalised."""
        x = torch.as_tensor(np.ascontiguousarray(frames) if isinstance(frames, np.ndarray) else frames)
        if x.dtype != torch.uint8 or x.ndim != 4 or x.shape[-1] != 3:
            raise ValueError(f"expected uint8 RGB frames (B, H, W, 3), got {x.dtype} {tuple(x.shape)}")
        x = x.to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
        s = self.cfg.image_size
        if x.shape[-2:] != (s, s):
            x = F.interpolate(x, size=(s, s), mode="bilinear", align_corners=False, antialias=True)
        return (x - self.mean) / self.std

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Preprocessed images (N, 3, S, S) -> embeddings z (N, M, D) (M = 1 for 'cls')."""
        cls, grid = self.encoder(x)
        if self.variant == "cls":
            return self.projector(cls)[:, None]
        g = math.isqrt(self.tokens)
        pooled = F.adaptive_avg_pool2d(grid, g).flatten(2).transpose(1, 2)      # (N, M, dim)
        return self.projector(pooled)

    def predict(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """z (B, T, M, D), actions (B, T, 3) physical -> (B, T, M, D): entry t predicts z_{t+1}."""
        return self.predictor(z, self.actions.normalize(actions))

    @torch.no_grad()
    def features(self, frames, batch_size: int = 256) -> np.ndarray:
        """uint8 frames (N, H, W, 3) -> flattened embeddings (N, M*D) float32 (eval mode)."""
        was_training = self.training
        self.eval()
        out = [self.encode(self.preprocess(frames[i:i + batch_size])).flatten(1).float().cpu().numpy()
               for i in range(0, len(frames), batch_size)]
        self.train(was_training)
        return np.concatenate(out) if out else np.zeros((0, self.tokens * self.cfg.latent_dim), np.float32)

    def describe(self) -> dict:
        return {"format": CHECKPOINT_FORMAT, "variant": self.variant, "config": asdict(self.cfg),
                "action_low": self.actions.low.tolist(), "action_high": self.actions.high.tolist()}

    def save(self, path, **extra) -> None:
        save_checkpoint(self, path, **extra)


def load_lewm(path, map_location="cpu") -> LeWM:
    """Rebuild a LeWM from `LeWM.save`'s file (eval mode)."""
    def build(p: dict) -> LeWM:
        cfg = LatentAblationConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in p["config"].items()})
        return LeWM(cfg, p["variant"], p["action_low"], p["action_high"])

    model = load_checkpoint(path, build, "LeWM", map_location=map_location,
                            missing_hint="rerun the latent ablation (stage 08)", corrupt_hint="rerun stage 08")
    return model.eval()


# ------------------------------------------------------------------------------------------
# training
# ------------------------------------------------------------------------------------------
class LeWMObjective(nn.Module):
    """Teacher-forced next-embedding MSE + lambda_sig * SIGReg over every frame's embedding."""

    def __init__(self, model: LeWM, cfg: LatentAblationConfig):
        super().__init__()
        self.model, self.cfg = model, cfg
        self.sigreg = SIGReg(cfg.sigreg_projections, cfg.sigreg_knots, cfg.sigreg_t_max)

    def forward(self, pixels: torch.Tensor, actions: torch.Tensor, generator=None) -> dict[str, torch.Tensor] | None:
        """pixels (B, T+1, S, S, 3) uint8, actions (B, T, 3) physical -> losses (scalars); None for a
        batch of one (no spread to regularise)."""
        b, w = pixels.shape[:2]
        if b < 2:
            return None
        m = self.model
        z = m.encode(m.preprocess(pixels.reshape(b * w, *pixels.shape[2:]))).reshape(b, w, m.tokens, -1)
        pred = m.predict(z[:, :-1], actions.to(z.device))
        tf = (pred - z[:, 1:]).square().mean()
        sig = self.sigreg(z.flatten(2).transpose(0, 1), generator)      # (T+1 groups, B samples, M*D)
        with torch.no_grad():
            copy = (z[:, :-1] - z[:, 1:]).square().mean()
            emb_std = z.flatten(2).std(dim=0).mean()
        return {"loss": tf + self.cfg.lambda_sig * sig, "tf": tf, "sig": sig, "tf_copy": copy, "emb_std": emb_std}


def train_lewm(variant: str, train: PixelWindows, val: PixelWindows, cfg: LatentAblationConfig, out_dir,
               device="cpu", action_low=DEFAULT_ACTION_LOW, action_high=DEFAULT_ACTION_HIGH,
               fingerprint: dict | None = None, stop_after_epoch: int | None = None) -> dict:
    """Train (or resume) one LeWM variant into out_dir/{checkpoint.pt, model.pt, history.json}, in full
    batches (BatchNorm, SIGReg).

    Returns {"model": LeWM (eval mode), "history": [...], "truncated": bool, "model_path": Path,
    "complete": bool}. stop_after_epoch simulates an interruption (tests)."""
    out_dir = Path(out_dir)
    device = torch.device(device)
    if len(train) == 0 or len(val) == 0:
        raise ValueError(f"LeWM {variant}: no {cfg.history_len + 1}-frame windows in the "
                         f"{'train' if len(train) == 0 else 'val'} episodes; lower latent.history_len")
    torch.manual_seed(seed_of(cfg.seed, "lewm", variant, "init"))
    model = LeWM(cfg, variant, action_low, action_high).to(device)
    objective = LeWMObjective(model, cfg).to(device)
    fingerprint = {**(fingerprint or {}), "variant": variant, "windows": [len(train), len(val)],
                   "config": {k: v for k, v in asdict(cfg).items() if k in LEWM_FIELDS}}
    groups = param_groups(model.named_parameters(), cfg.weight_decay, no_decay=("pos", "token"))
    trainer = Trainer(f"LeWM-{variant}", model, train, val, cfg, cfg.epochs, out_dir, device, fingerprint, groups,
                      tag=("lewm", variant), val_tag=("lewm-val",), val_seed=("lewm-val", "sigreg"), full_batches=True,
                      logger=log)
    history = trainer.run(lambda batch, generator, step: objective(*batch, generator), stop_after_epoch)
    trainer.write_history(variant=variant, train_windows=len(train), val_windows=len(trainer.val_rows))
    model_path = out_dir / "model.pt"
    if trainer.complete:
        model.save(model_path, epochs=trainer.epoch, truncated=trainer.truncated)
    return {"model": model.eval(), "history": history, "truncated": trainer.truncated, "model_path": model_path,
            "complete": trainer.complete}
