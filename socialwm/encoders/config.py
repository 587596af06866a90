"""Typed configs for the frozen visual encoder and the encode-cache stage (02).

Per-field bounds live in ``field(metadata=...)`` (``min``/``max``/``choices``) so the params loader
can validate YAML generically; ``__post_init__`` re-checks them (and the cross-field rules) so a
config built directly in Python is validated the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from socialwm.schema import check_bounds

ENCODER_NAMES = ("efficientnet_lite0", "dinov2_vits14")
DINOV2_PATCH_SIZE = 14


@dataclass(frozen=True)
class EncoderConfig:
    """Which frozen encoder turns an RGB frame into M tokens of C dims.

    name: encoder in the registry; tokens: M, a square number (M = g*g pooled grid);
    image_size: side S in pixels the frame is resized to before encoding (DINOv2: multiple of 14);
    variant: which representation downstream uses ('patch' = M pooled patch tokens,
    'global' = one CLS / global-average-pool vector); the cache always stores both.
    dinov2_checkpoint: local path of the official ViT-S/14 backbone file (dinov2_vits14 only);
    device: 'auto' picks CUDA when available; dtype: storage dtype of cached features.
    runtime: what runs the backbone on the CPU: 'torch' (eager) or 'openvino' (compiled from the same
    weights, fp32, equal to torch within 1e-4 relative; docs/benchmarks.md); CUDA always runs torch.
    """

    name: str = field(default="efficientnet_lite0", metadata={"choices": list(ENCODER_NAMES)})
    tokens: int = field(default=16, metadata={"min": 1, "max": 1024})
    image_size: int = field(default=128, metadata={"min": 28, "max": 1024})
    variant: str = field(default="patch", metadata={"choices": ["patch", "global"]})
    dinov2_checkpoint: str = "checkpoints/dinov2_vits14_pretrain.pth"
    device: str = field(default="auto", metadata={"choices": ["auto", "cpu", "cuda"]})
    dtype: str = field(default="float16", metadata={"choices": ["float16"]})
    runtime: str = field(default="torch", metadata={"choices": ["torch", "openvino"]})

    def __post_init__(self):
        check_bounds(self)
        grid = math.isqrt(self.tokens)
        if grid * grid != self.tokens:
            raise ValueError(f"EncoderConfig.tokens={self.tokens}: must be a square number (4, 9, 16, ...)")
        if self.name == "dinov2_vits14" and self.image_size % DINOV2_PATCH_SIZE != 0:
            raise ValueError(
                f"EncoderConfig.image_size={self.image_size}: dinov2_vits14 needs a multiple of "
                f"{DINOV2_PATCH_SIZE} (e.g. 56, 112, 224)")

    @property
    def grid(self) -> int:
        """Side g of the pooled token grid (M = g*g)."""
        return math.isqrt(self.tokens)


@dataclass(frozen=True)
class EncodeCacheConfig:
    """How stage 02 streams frames through the encoder.

    batch_size: frames decoded + encoded per step (bounds memory);
    num_threads: torch intra-op CPU threads (0 = leave torch's default);
    decode_workers: threads decoding JPEG frames ahead of the encoder;
    cuda_autocast: reduced-precision autocast used on CUDA only ('none' = fp32 everywhere).
    """

    batch_size: int = field(default=64, metadata={"min": 1, "max": 4096})
    num_threads: int = field(default=0, metadata={"min": 0, "max": 256})
    decode_workers: int = field(default=2, metadata={"min": 1, "max": 64})
    cuda_autocast: str = field(default="bfloat16", metadata={"choices": ["bfloat16", "float16", "none"]})

    def __post_init__(self):
        check_bounds(self)
