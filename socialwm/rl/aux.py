"""Falcon's three auxiliary tasks on the policy's core output (training only; docs/method.md).

Heads: the number of humans (cross-entropy over 0..aux_humans), the current positions of the nearest
aux_humans humans in the robot frame (masked MSE), their next aux_future_points path points (masked MSE; this
head also reads the true current positions and count, as Falcon's). Each loss weighs rl.aux_weight. Their
targets are the simulator's (socialwm.rl.env.privileged) and never enter an observation.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from socialwm.rl.config import RLConfig


def _mlp(i: int, o: int, h: int = 128) -> nn.Module:
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, o))


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the entries whose human is present; pred / target (B, H, ..., 2), mask (B, H)."""
    m = mask.reshape(*mask.shape, *([1] * (pred.dim() - mask.dim())))
    err = ((pred - target) ** 2 * m).sum()
    return err / (m.expand_as(pred).sum() + 1e-6)


class FalconAux(nn.Module):
    def __init__(self, cfg: RLConfig):
        super().__init__()
        self.n, self.f, self.w = cfg.aux_humans, cfg.aux_future_points, cfg.aux_weight
        h = cfg.hidden
        self.count = _mlp(h, self.n + 1)
        self.pos = _mlp(h, self.n * 2)
        self.future = _mlp(h + self.n * 2 + self.n + 1, self.n * self.f * 2)

    def loss(self, feat: torch.Tensor, targets: dict) -> tuple[torch.Tensor, dict]:
        """targets: count (B,) long, pos (B, H, 2), mask (B, H), future (B, H, F, 2); returns the weighted sum
        and each term."""
        b = feat.shape[0]
        count, pos, mask, fut = targets["count"], targets["pos"], targets["mask"], targets["future"]
        l_count = F.cross_entropy(self.count(feat), count)
        l_pos = masked_mse(self.pos(feat).reshape(b, self.n, 2), pos, mask)
        cond = torch.cat([feat, pos.reshape(b, -1), F.one_hot(count, self.n + 1).float()], dim=1)
        l_fut = masked_mse(self.future(cond).reshape(b, self.n, self.f, 2), fut, mask)
        total = self.w * (l_count + l_pos + l_fut)
        return total, {"aux_count": l_count.item(), "aux_pos": l_pos.item(), "aux_future": l_fut.item()}
