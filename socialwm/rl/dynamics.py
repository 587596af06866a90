"""NavThinker's latent dynamics model, reduced (docs/method.md): a recurrent state-space model in the style of
Dreamer, trained online from a replay buffer of the row's own transitions; its detached, LayerNorm'd
deterministic state is an extra input of the policy.

State: a deterministic GRU state h_t (rl.dyn_deter) and a Gaussian latent z_t (rl.dyn_stoch).
h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}]) predicts the step ahead through the prior p(z_t | h_t); the posterior
q(z_t | h_t, e_t) reads the observation e_t = enc(depth scan_t, point goal_t). Decoders on (h_t, z_t): the depth
scan, the humans' positions and next path points in the robot frame (training targets only), and the reward of
the step into t. Loss: the weighted decoder losses + rl.dyn_kl_weight x max(KL(q || p), rl.dyn_free_nats).
It observes exactly what the policy observes; human state only appears as a decoder target.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from socialwm.rl.aux import masked_mse
from socialwm.rl.config import RLConfig
from socialwm.rl.env import ACTIONS


def _mlp(i: int, o: int, h: int = 128) -> nn.Module:
    return nn.Sequential(nn.Linear(i, h), nn.ELU(), nn.Linear(h, o))


class LatentDynamics(nn.Module):
    def __init__(self, cfg: RLConfig):
        super().__init__()
        self.cfg = cfg
        r, d, z = cfg.depth_rays, cfg.dyn_deter, cfg.dyn_stoch
        self.n_h, self.n_f = cfg.aux_humans, cfg.aux_future_points
        self.n_act = len(ACTIONS) + 1
        self.enc = nn.Sequential(nn.Linear(r + 3, 128), nn.ELU())
        self.gru = nn.GRUCell(z + self.n_act, d)
        self.prior = _mlp(d, 2 * z)
        self.post = _mlp(d + 128, 2 * z)
        self.dec_depth = _mlp(d + z, r)
        self.dec_humans = _mlp(d + z, self.n_h * (1 + self.n_f) * 2)
        self.dec_reward = _mlp(d + z, 1)
        self.norm = nn.LayerNorm(d, elementwise_affine=False)

    def initial(self, b: int) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(b, self.cfg.dyn_deter), torch.zeros(b, self.cfg.dyn_stoch)

    @staticmethod
    def _gauss(stats: torch.Tensor):
        mean, std = stats.chunk(2, dim=-1)
        return mean, F.softplus(std) + 0.1

    def observe(self, h, z, prev, scan, goal, first, noise: torch.Tensor | None = None):
        """One step: (h_{t-1}, z_{t-1}), the previous action index + 1 (B,) long, scan_t (B, R), goal_t (B, 3),
        first (B,) bool (episode start: the state restarts) -> h_t, z_t (the posterior's mean without noise),
        prior and posterior (mean, std)."""
        keep = (~first).float().unsqueeze(1)
        h, z = h * keep, z * keep
        h = self.gru(torch.cat([z, F.one_hot(prev, self.n_act).float()], dim=1), h)
        prior = self._gauss(self.prior(h))
        post = self._gauss(self.post(torch.cat([h, self.enc(torch.cat([scan, goal], dim=1))], dim=1)))
        z = post[0] if noise is None else post[0] + post[1] * noise
        return h, z, prior, post

    def feature(self, h: torch.Tensor) -> torch.Tensor:
        """The policy's extra input: LayerNorm(h), detached."""
        return self.norm(h).detach()

    def loss(self, batch: dict, gen: torch.Generator) -> tuple[torch.Tensor, dict]:
        """batch: (B, L, ...) tensors scan, goal, prev, reward_prev, first, pos, mask, future."""
        cfg = self.cfg
        b, seq = batch["scan"].shape[:2]
        h, z = self.initial(b)
        feats, kls = [], []
        for t in range(seq):
            first = batch["first"][:, t] | (t == 0)
            noise = torch.randn(b, cfg.dyn_stoch, generator=gen)
            h, z, (pm, ps), (qm, qs) = self.observe(h, z, batch["prev"][:, t], batch["scan"][:, t],
                                                     batch["goal"][:, t], first, noise)
            kl = (torch.log(ps / qs) + (qs ** 2 + (qm - pm) ** 2) / (2 * ps ** 2) - 0.5).sum(-1)
            feats.append(torch.cat([h, z], dim=1))
            kls.append(kl)
        feat = torch.stack(feats, 1)                                    # (B, L, D + Z)
        kl = torch.stack(kls, 1)
        l_depth = F.mse_loss(self.dec_depth(feat), batch["scan"])
        hum = self.dec_humans(feat).reshape(b, seq, self.n_h, 1 + self.n_f, 2)
        target = torch.cat([batch["pos"].unsqueeze(3), batch["future"]], dim=3)
        l_hum = masked_mse(hum, target, batch["mask"])
        valid = (~batch["first"]).float()
        valid[:, 0] = 0.0
        l_rew = (((self.dec_reward(feat).squeeze(-1) - batch["reward_prev"]) ** 2) * valid).sum() / (valid.sum() + 1e-6)
        l_kl = torch.clamp(kl.mean(), min=cfg.dyn_free_nats)
        total = (cfg.dyn_depth_weight * l_depth + cfg.dyn_humans_weight * l_hum + cfg.dyn_reward_weight * l_rew
                 + cfg.dyn_kl_weight * l_kl)
        return total, {"dyn_depth": l_depth.item(), "dyn_humans": l_hum.item(), "dyn_reward": l_rew.item(),
                       "dyn_kl": kl.mean().item()}


class Replay:
    """Ring buffer of the lockstep envs' observations, one row per env (capacity rl.dyn_buffer in all)."""

    KEYS = ("scan", "goal", "prev", "reward_prev", "first", "pos", "mask", "future")

    def __init__(self, cfg: RLConfig, n_envs: int):
        self.n = n_envs
        self.cap = cap = max(cfg.dyn_buffer // n_envs, cfg.dyn_seq + 1)
        h, f, r = cfg.aux_humans, cfg.aux_future_points, cfg.depth_rays
        self.data = {"scan": np.zeros((n_envs, cap, r), np.float32), "goal": np.zeros((n_envs, cap, 3), np.float32),
                     "prev": np.zeros((n_envs, cap), np.int64), "reward_prev": np.zeros((n_envs, cap), np.float32),
                     "first": np.zeros((n_envs, cap), bool), "pos": np.zeros((n_envs, cap, h, 2), np.float32),
                     "mask": np.zeros((n_envs, cap, h), np.float32),
                     "future": np.zeros((n_envs, cap, h, f, 2), np.float32)}
        self.ptr = self.size = 0

    def __len__(self) -> int:
        return self.size * self.n

    def state(self) -> dict:
        return {"data": self.data, "ptr": self.ptr, "size": self.size}

    def load(self, st: dict) -> None:
        self.data = {k: np.array(v) for k, v in st["data"].items()}
        self.ptr, self.size = int(st["ptr"]), int(st["size"])

    def add(self, **rows) -> None:
        """One (n_envs, ...) row per key."""
        for k in self.KEYS:
            self.data[k][:, self.ptr] = rows[k]
        self.ptr = (self.ptr + 1) % self.cap
        self.size = min(self.size + 1, self.cap)

    def sample(self, rng: np.random.Generator, b: int, seq: int) -> dict:
        env = rng.integers(self.n, size=b)
        if self.size < self.cap:
            start = rng.integers(0, max(self.size - seq, 0) + 1, size=b)
        else:
            start = self.ptr + rng.integers(0, self.cap - seq + 1, size=b)
        idx = (start[:, None] + np.arange(min(seq, self.size))[None, :]) % self.cap
        out = {k: torch.from_numpy(v[env[:, None], idx]) for k, v in self.data.items()}
        return out
