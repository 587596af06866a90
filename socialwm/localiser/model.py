"""The depth CNN: an RGB view -> the depth of each of its columns (the depth camera's row).

In our 2.5D world walls and furniture stand floor to ceiling, so a column's depth is written in the
image as how far the floor and the ceiling reach up and down it. The CNN keeps the columns (every conv
strides the height only) and then mixes neighbouring columns: conv widths `LocaliserConfig.channels`,
each halving the height; the remaining height is flattened into the channels and two 1-D convs across the
columns end in one log depth per column. The image is first resized to input_height x rays (area
averaging), so each output is one ray of `socialwm.sim.render.ray_offsets(rays, hfov)`. `scale` (set by
stage 04's calibration, 1.0 before) multiplies the predicted depth.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn as nn

from socialwm.checkpoints import load_checkpoint, save_checkpoint
from socialwm.config import to_dict
from socialwm.localiser.config import LocaliserConfig

KIND = "depth_from_rgb"


class DepthFromRGB(nn.Module):
    def __init__(self, cfg: LocaliserConfig, scale: float = 1.0):
        super().__init__()
        self.cfg = cfg
        layers, c = [], 3
        for width in cfg.channels:
            layers += [nn.Conv2d(c, int(width), 3, stride=(2, 1), padding=1), nn.BatchNorm2d(int(width)),
                       nn.ReLU(inplace=True)]
            c = int(width)
        self.conv = nn.Sequential(*layers)
        flat = c * (cfg.input_height >> len(cfg.channels))
        self.columns = nn.Sequential(nn.Conv1d(flat, 64, 5, padding=2), nn.ReLU(inplace=True),
                                     nn.Conv1d(64, 64, 5, padding=2), nn.ReLU(inplace=True), nn.Conv1d(64, 1, 1))
        self.register_buffer("scale", torch.tensor(float(scale)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, 3, input_height, rays) in [0, 1] -> (B, rays) log depth [log m], before `scale`."""
        return self.columns(self.conv(x).flatten(1, 2))[:, 0]

    def resize(self, images: np.ndarray) -> np.ndarray:
        """(B, H, W, 3) uint8 -> (B, input_height, rays, 3) uint8 (area averaging)."""
        size = (self.cfg.rays, self.cfg.input_height)
        return np.stack([cv2.resize(np.ascontiguousarray(im), size, interpolation=cv2.INTER_AREA) for im in images])

    @staticmethod
    def to_input(resized: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, h, w, 3) uint8 -> (B, 3, h, w) float in [0, 1]."""
        x = torch.as_tensor(resized)
        return x.permute(0, 3, 1, 2).float() / 255.0

    @torch.inference_mode()
    def predict(self, images: np.ndarray) -> np.ndarray:
        """(B, H, W, 3) uint8 RGB views -> (B, rays) float64 depth [m], scaled and clipped to (0, max_depth_m]."""
        self.eval()
        x = self.to_input(self.resize(np.asarray(images, np.uint8))).to(self.scale.device)
        depth = self(x).exp() * self.scale
        return depth.clamp(1e-3, self.cfg.max_depth_m).double().cpu().numpy()

    def describe(self) -> dict:
        return {"kind": KIND, "config": to_dict(self.cfg)}

    def save(self, path, **extra) -> None:
        save_checkpoint(self, path, **extra)


def load_depth_model(path, map_location="cpu") -> DepthFromRGB:
    """The stage-04 depth CNN (in eval mode)."""
    def build(payload):
        cfg = payload["config"]
        return DepthFromRGB(LocaliserConfig(**{**cfg, "channels": tuple(cfg["channels"])}))

    return load_checkpoint(path, build, "goal-localiser depth", kind=KIND, map_location=map_location,
                           missing_hint="run stage 04 (make train_cvae)",
                           corrupt_hint="delete it and rerun stage 04 (make train_cvae)").eval()
