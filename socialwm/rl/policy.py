"""The learned baselines' actor-critic (torch): a 1-D convolutional encoder of the depth-scan stack, the point
goal through Linear(3 -> 32), a 32-d previous-action embedding, a fully connected core, actor and critic heads.

The released methods use a ResNet over a 256 x 256 depth image and a 2-layer LSTM of 512; ours reads one depth
row (socialwm.rl.env) and a frame stack instead of the LSTM (docs/method.md says why). `extra_dim` > 0 appends
a feature vector after the core (NavThinker's detached dynamics state), as NavThinker concatenates its world
model's state after the LSTM.
"""
from __future__ import annotations

import torch
from torch import nn

from socialwm.rl.config import RLConfig
from socialwm.rl.env import ACTIONS


def split_obs(obs: torch.Tensor, cfg: RLConfig):
    """(B, D) observation vectors -> depth (B, K, R), goal (B, 3), previous action index + 1 (B,) long."""
    kr = cfg.frame_stack * cfg.depth_rays
    depth = obs[:, :kr].reshape(-1, cfg.frame_stack, cfg.depth_rays)
    return depth, obs[:, kr:kr + 3], obs[:, kr + 3].round().long()


def _init(layer: nn.Module, gain: float = 2 ** 0.5) -> nn.Module:
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class DepthEncoder(nn.Module):
    """(B, K, R) scans -> (B, out) features: two strided 1-D convolutions and a linear layer."""

    def __init__(self, k: int, rays: int, out: int):
        super().__init__()
        self.conv = nn.Sequential(_init(nn.Conv1d(k, 32, 5, stride=2, padding=2)), nn.ReLU(),
                                  _init(nn.Conv1d(32, 64, 5, stride=2, padding=2)), nn.ReLU(), nn.Flatten())
        n = 64 * ((((rays + 1) // 2) + 1) // 2)
        self.fc = nn.Sequential(_init(nn.Linear(n, out)), nn.ReLU())

    def forward(self, depth: torch.Tensor) -> torch.Tensor:
        return self.fc(self.conv(depth))


class ActorCritic(nn.Module):
    def __init__(self, cfg: RLConfig, extra_dim: int = 0):
        super().__init__()
        self.cfg, self.extra_dim = cfg, extra_dim
        h = cfg.hidden
        self.depth = DepthEncoder(cfg.frame_stack, cfg.depth_rays, h)
        self.goal = nn.Sequential(_init(nn.Linear(3, 32)), nn.ReLU())
        self.prev_action = nn.Embedding(len(ACTIONS) + 1, 32)
        layers, width = [], h + 64
        for _ in range(cfg.layers):
            layers += [_init(nn.Linear(width, h)), nn.ReLU()]
            width = h
        self.core = nn.Sequential(*layers)
        self.actor = _init(nn.Linear(h + extra_dim, len(ACTIONS)), 0.01)
        self.critic = _init(nn.Linear(h + extra_dim, 1), 1.0)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        """(B, hidden) core output (what Falcon's auxiliary heads read)."""
        depth, goal, prev = split_obs(obs, self.cfg)
        return self.core(torch.cat([self.depth(depth), self.goal(goal), self.prev_action(prev)], dim=1))

    def heads(self, feat: torch.Tensor, extra: torch.Tensor | None):
        x = feat if extra is None or self.extra_dim == 0 else torch.cat([feat, extra], dim=1)
        return self.actor(x), self.critic(x).squeeze(1)

    def forward(self, obs: torch.Tensor, extra: torch.Tensor | None = None):
        """(logits (B, 4), value (B,), core features (B, hidden))."""
        feat = self.features(obs)
        logits, value = self.heads(feat, extra)
        return logits, value, feat
