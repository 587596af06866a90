"""The frozen-encoder interface shared by every pretrained backbone.

An encoder maps uint8 RGB frames to spatial tokens:
    preprocess(frames (B,H,W,3) uint8) -> x (B,3,S,S) float, ImageNet-normalised, on the encoder's device
    forward(x) -> tokens (B, M, C): the backbone's patch grid adaptively average-pooled to g x g = M
    global_embedding(x) -> (B, C): CLS token (ViT) or global average pool (CNN)
    features(x) -> (tokens, global) from one backbone pass.
Subclasses implement ``backbone(x) -> (grid (B,C,h,w), global (B,C))`` in torch; ``use_runtime``
routes those passes through another CPU inference runtime (encoders/runtime.py).
"""
from __future__ import annotations

import math
import os

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from socialwm.io import sha256_file

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

_SHA_CACHE: dict[tuple, str] = {}


def file_sha256(path: str) -> str:
    """sha256 hex digest of a file (memoised on path, size and mtime)."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if key not in _SHA_CACHE:
        _SHA_CACHE[key] = sha256_file(path)
    return _SHA_CACHE[key]


class FrozenEncoder(nn.Module):
    """Base class: frozen (eval mode forever, no grads) pretrained image encoder."""

    name: str = "base"
    dim: int = 0
    weights_path: str | None = None
    weights_sha256: str | None = None
    runtime: str = "torch"

    def __init__(self, tokens: int, image_size: int):
        super().__init__()
        grid = math.isqrt(tokens)
        if grid * grid != tokens:
            raise ValueError(f"tokens={tokens} must be a square number")
        self.tokens = tokens
        self.grid = grid
        self.image_size = image_size
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self._compiled = None  # the backbone in another runtime (use_runtime), None = torch eager

    # -- freezing ---------------------------------------------------------------------------
    def freeze(self) -> "FrozenEncoder":
        for p in self.parameters():
            p.requires_grad_(False)
        return super().train(False)

    def train(self, mode: bool = True) -> "FrozenEncoder":
        """Frozen: stays in eval mode (BatchNorm statistics never update) whatever ``mode`` is."""
        return super().train(False)

    @property
    def device(self) -> torch.device:
        return self.mean.device

    # -- input handling (the one place) -------------------------------------------------------
    def preprocess(self, frames) -> torch.Tensor:
        """uint8 RGB frames (B,H,W,3) numpy/tensor, one (H,W,3) frame, or a list of frames of any
        sizes -> (B,3,S,S) float32 on the encoder's device, resized (bilinear, antialiased) to
        S = image_size and normalised with ImageNet mean/std (what both checkpoints expect; for the
        EfficientNet-Lite0 weights it gives lower-entropy ImageNet predictions than TF's 127/128)."""
        if isinstance(frames, (list, tuple)):
            return torch.cat([self.preprocess(f) for f in frames], dim=0)
        x = torch.from_numpy(np.ascontiguousarray(frames)) if isinstance(frames, np.ndarray) else frames
        if x.ndim == 3:
            x = x[None]
        if x.ndim != 4 or x.shape[-1] != 3:
            raise ValueError(f"expected uint8 RGB frames (B,H,W,3), got shape {tuple(x.shape)}")
        if x.dtype != torch.uint8:
            raise ValueError(f"expected uint8 frames, got {x.dtype}")
        x = x.to(self.device, non_blocking=True).permute(0, 3, 1, 2).float().div_(255.0)
        if x.shape[-2:] != (self.image_size, self.image_size):
            x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear",
                              align_corners=False, antialias=True)
        return (x - self.mean) / self.std

    def use_runtime(self, runtime: str) -> "FrozenEncoder":
        """'torch' (eager) or 'openvino' (CPU only: the backbone compiled from these weights)."""
        if runtime == "openvino":
            if self.device.type != "cpu":
                raise ValueError(f"encoder.runtime=openvino runs on the CPU, not {self.device}")
            from socialwm.encoders.runtime import OpenVINOBackbone
            self._compiled = OpenVINOBackbone(self)
        elif runtime != "torch":
            raise ValueError(f"encoder.runtime={runtime!r}: must be 'torch' or 'openvino'")
        else:
            self._compiled = None
        self.runtime = runtime
        return self

    def run_backbone(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``backbone`` in the encoder's runtime."""
        return self.backbone(x) if self._compiled is None else self._compiled(x)

    # -- features -----------------------------------------------------------------------------
    def backbone(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (B,3,S,S) -> (grid (B,C,h,w) spatial features, global (B,C))."""
        raise NotImplementedError

    def pool_tokens(self, grid: torch.Tensor) -> torch.Tensor:
        """(B,C,h,w) -> (B,M,C) by adaptive average pooling to g x g, row-major."""
        return F.adaptive_avg_pool2d(grid, self.grid).flatten(2).transpose(1, 2)

    def features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One backbone pass -> (tokens (B,M,C), global (B,C))."""
        grid, glob = self.run_backbone(x)
        return self.pool_tokens(grid), glob

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B,3,S,S) preprocessed -> tokens (B,M,C)."""
        return self.pool_tokens(self.run_backbone(x)[0])

    def global_embedding(self, x: torch.Tensor) -> torch.Tensor:
        """x (B,3,S,S) preprocessed -> (B,C)."""
        return self.run_backbone(x)[1]

    def describe(self) -> dict:
        """What a manifest records about this encoder."""
        return {"encoder": self.name, "dim": self.dim, "tokens": self.tokens,
                "image_size": self.image_size, "runtime": self.runtime,
                "weights": {"file": os.path.basename(self.weights_path) if self.weights_path else None,
                            "sha256": self.weights_sha256}}
