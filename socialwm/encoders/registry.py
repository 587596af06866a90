"""The encoder registry: ``make_encoder(EncoderConfig) -> FrozenEncoder`` is the one way to build one."""
from __future__ import annotations

import torch

from socialwm.device import resolve_device
from socialwm.encoders.base import FrozenEncoder
from socialwm.encoders.config import EncoderConfig
from socialwm.encoders.dinov2 import DinoV2ViTS14Encoder
from socialwm.encoders.efficientnet_lite import EfficientNetLite0Encoder

ENCODERS = {
    "efficientnet_lite0": lambda cfg: EfficientNetLite0Encoder(tokens=cfg.tokens, image_size=cfg.image_size),
    "dinov2_vits14": lambda cfg: DinoV2ViTS14Encoder(tokens=cfg.tokens, image_size=cfg.image_size,
                                                     checkpoint=cfg.dinov2_checkpoint),
}


def make_encoder(cfg: EncoderConfig, device: str | torch.device | None = None) -> FrozenEncoder:
    """Build the frozen encoder named by cfg on cfg.device (or the given device), its backbone in
    cfg.runtime on the CPU (torch on CUDA)."""
    if cfg.name not in ENCODERS:
        raise ValueError(f"encoder.name={cfg.name!r}: must be one of {sorted(ENCODERS)}")
    enc = ENCODERS[cfg.name](cfg)
    dev = resolve_device(cfg.device) if device is None else torch.device(device)
    enc = enc.to(dev)
    return enc.use_runtime(cfg.runtime) if dev.type == "cpu" else enc
