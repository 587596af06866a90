"""The CVAE trajectory proposer G_theta (paper section 3.5, eq. gen and eq. cvae).

Goal-independent: it proposes K plausible H-step action chunks from what the robot has seen and
done, and the planner's world model judges them afterwards.

Condition c_t. The current latent z_t (M, D) of the frozen world model's projector
(`WorldModel.encode`) and the last T-1 nominal actions a_{t-T+1:t-1} (T = the world model's
history_len). The paper conditions on z_{t-T+1:t}; we keep the latent of the current frame only,
since the action history already carries the recent motion and the earlier latents add M x D
numbers each. The M tokens are layer-normalised and flattened in place (a pedestrian on the left
is not one on the right), concatenated with the history (normalised actions plus a valid flag per
step: steps before the episode start are zero-padded and flagged 0) and mapped by an MLP to
c (hidden,). (A shared per-token projection before the flatten looked cheaper, but under the L1
loss it could lose one action axis for good, a saddle that the flat layer does not have.)

Encoder q(u | a, c): MLP([c, a_chunk]) -> mean, log-variance of u (latent_dim,).
Decoder D(u, c):     MLP([c, u]) -> a_chunk (H, 3).
Prior p(u) = N(0, I). Loss (eq. cvae): sum over the H x 3 chunk elements of |a - D(u, c)|, u drawn
from q by reparameterisation, + beta * KL(q || p) in nats, both averaged over the batch.

Units. Chunks and histories enter and leave the public methods in physical body-frame units
(fwd [m], lat [m], yaw [rad] per step); inside, the CVAE's `ActionNormalizer` (the world model's
class, built with the same bounds) maps each axis's bounds onto [-1, 1], where the L1 loss lives.
"""
from __future__ import annotations

from dataclasses import asdict

import torch
from torch import nn

from socialwm.checkpoints import load_checkpoint, save_checkpoint
from socialwm.cvae.config import CVAEConfig
from socialwm.planner.proposer import HistorySampler
from socialwm.wm.model import DEFAULT_ACTION_HIGH, DEFAULT_ACTION_LOW, ActionNormalizer

CHECKPOINT_FORMAT = 1
LOG_VAR_MIN, LOG_VAR_MAX = -10.0, 10.0


def randn_rows(shape: tuple, generator, device=None) -> torch.Tensor:
    """(B, *shape) standard normal draws, row b from generator[b] (a list: one torch.Generator, or None
    for torch's global RNG, per row), so a row's draws do not depend on the other rows; generator a
    single Generator or None: shape must start with B, drawn in one call."""
    if isinstance(generator, (list, tuple)):
        return torch.stack([torch.randn(shape, generator=g, device=device) for g in generator])
    return torch.randn(shape, generator=generator, device=device)


def mlp(n_in: int, hidden: int, n_out: int, layers: int, dropout: float) -> nn.Sequential:
    """`layers` hidden layers of width `hidden` with GELU, then a linear output."""
    mods, width = [], n_in
    for _ in range(layers):
        mods += [nn.Linear(width, hidden), nn.GELU()]
        width = hidden
    if dropout > 0:
        mods.append(nn.Dropout(dropout))
    mods.append(nn.Linear(width, n_out))
    return nn.Sequential(*mods)


class CVAE(nn.Module):
    """Conditional VAE over H-step action chunks.

    tokens / dim: M and D of the world model's latents z_t; history_len: the world model's T (the
    condition holds T-1 past actions); horizon_len: H, the chunk length; action_low / action_high:
    per-axis command bounds (fwd, lat [m], yaw [rad]), the world model's.
    """

    def __init__(self, cfg: CVAEConfig, tokens: int, dim: int, history_len: int, horizon_len: int,
                 action_low=DEFAULT_ACTION_LOW, action_high=DEFAULT_ACTION_HIGH):
        super().__init__()
        if min(tokens, dim, history_len, horizon_len) < 1:
            raise ValueError(f"CVAE needs tokens, dim, history_len, horizon_len >= 1, got "
                             f"{tokens}, {dim}, {history_len}, {horizon_len}")
        self.cfg, self.tokens, self.dim = cfg, tokens, dim
        self.history_len, self.horizon_len = history_len, horizon_len
        self.n_hist = history_len - 1
        self.actions = ActionNormalizer(action_low, action_high)
        self.token_norm = nn.LayerNorm(dim)
        cond_in = tokens * dim + 4 * self.n_hist
        self.condition_net = nn.Sequential(mlp(cond_in, cfg.hidden, cfg.hidden, cfg.layers, cfg.dropout), nn.GELU())
        self.encoder = mlp(cfg.hidden + 3 * horizon_len, cfg.hidden, 2 * cfg.latent_dim, cfg.layers, cfg.dropout)
        self.decoder = mlp(cfg.hidden + cfg.latent_dim, cfg.hidden, 3 * horizon_len, cfg.layers, cfg.dropout)

    # ---- pieces ------------------------------------------------------------------------------
    def history_features(self, a_hist: torch.Tensor) -> torch.Tensor:
        """a_hist (B, t, 3) physical past actions, oldest first, the last issued at frame t-1; NaN rows
        (and missing rows when t < T-1) are steps before the episode start -> (B, T-1, 4): normalised
        action (0 where padded) and a valid flag."""
        b = a_hist.shape[0]
        a_hist = a_hist[:, a_hist.shape[1] - self.n_hist:] if a_hist.shape[1] > self.n_hist else a_hist
        if a_hist.shape[1] < self.n_hist:
            pad = a_hist.new_full((b, self.n_hist - a_hist.shape[1], 3), float("nan"))
            a_hist = torch.cat([pad, a_hist], dim=1)
        valid = ~torch.isnan(a_hist).any(dim=-1, keepdim=True)
        norm = self.actions.normalize(torch.nan_to_num(a_hist)).clamp(-1, 1) * valid
        return torch.cat([norm, valid.to(norm.dtype)], dim=-1)

    def condition(self, z_t: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        """z_t (B, M, D) current latent, a_hist (B, t<=T-1, 3) physical -> c (B, hidden)."""
        if z_t.shape[1:] != (self.tokens, self.dim):
            raise ValueError(f"CVAE expects z_t of shape (B, {self.tokens}, {self.dim}), got {tuple(z_t.shape)}")
        h = self.token_norm(z_t.float()).flatten(1)
        hist = self.history_features(a_hist.to(h.dtype)).flatten(1)
        return self.condition_net(torch.cat([h, hist], dim=-1))

    def posterior(self, chunk_norm: torch.Tensor, c: torch.Tensor):
        """q(u | a, c): chunk (B, H, 3) normalised, c (B, hidden) -> mean, log_var (B, latent_dim)."""
        mean, log_var = self.encoder(torch.cat([c, chunk_norm.flatten(1)], dim=-1)).chunk(2, dim=-1)
        return mean, log_var.clamp(LOG_VAR_MIN, LOG_VAR_MAX)

    def decode(self, u: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """D(u, c): u (..., latent_dim), c (..., hidden) -> chunk (..., H, 3) normalised (unclipped)."""
        out = self.decoder(torch.cat([c, u], dim=-1))
        return out.view(*out.shape[:-1], self.horizon_len, 3)

    # ---- training ----------------------------------------------------------------------------
    def forward(self, z_t: torch.Tensor, a_hist: torch.Tensor, chunk: torch.Tensor, beta: float = 1.0) -> dict:
        """Eq. cvae on a batch: z_t (B, M, D), a_hist (B, T-1, 3), chunk (B, H, 3) physical.
        Returns loss, recon (L1 summed over the chunk), l1 (per element), kl (nats per chunk); batch means."""
        c = self.condition(z_t, a_hist)
        target = self.actions.normalize(chunk)
        mean, log_var = self.posterior(target, c)
        u = mean + torch.exp(0.5 * log_var) * torch.randn_like(mean)
        err = (self.decode(u, c) - target).abs()
        recon = err.flatten(1).sum(-1).mean()
        kl = (0.5 * (mean.square() + log_var.exp() - 1.0 - log_var)).sum(-1).mean()
        return {"loss": recon + beta * kl, "recon": recon, "l1": err.mean(), "kl": kl}

    # ---- inference ---------------------------------------------------------------------------
    @torch.no_grad()
    def sample(self, z_t: torch.Tensor, a_hist: torch.Tensor, k: int, include_mean: bool = False,
               temperature: float = 1.0, generator: torch.Generator | None = None) -> torch.Tensor:
        """K candidate chunks per context, all in one batch.

        z_t (B, M, D) current latents (`WorldModel.encode` of the current frame's tokens);
        a_hist (B, t<=T-1, 3) the past nominal actions in physical units (NaN rows or t < T-1 = before
        the episode start); k candidates drawn from the prior u ~ N(0, temperature^2 I).
        include_mean: candidate 0 is the zero-noise decode D(0, c) (the prior's mode), the other k-1
        are random; generator: one for the batch, or a list of B (one per context, `randn_rows`).
        Returns (B, k, H, 3) physical units, clipped to the action bounds."""
        c = self.condition(z_t, a_hist)
        b = c.shape[0]
        shape = (k, self.cfg.latent_dim) if isinstance(generator, (list, tuple)) else (b, k, self.cfg.latent_dim)
        u = randn_rows(shape, generator, c.device) * temperature
        if include_mean:
            u[:, 0] = 0.0
        chunk = self.decode(u, c[:, None].expand(b, k, c.shape[-1]))
        return self.actions.denormalize(chunk.clamp(-1.0, 1.0))

    @torch.no_grad()
    def reconstruct(self, z_t: torch.Tensor, a_hist: torch.Tensor, chunk: torch.Tensor) -> torch.Tensor:
        """Posterior-mean reconstruction D(E_q[u], c) of recorded chunks (B, H, 3), physical, clipped."""
        c = self.condition(z_t, a_hist)
        mean, _ = self.posterior(self.actions.normalize(chunk), c)
        return self.actions.denormalize(self.decode(mean, c).clamp(-1.0, 1.0))

    # ---- checkpoints -------------------------------------------------------------------------
    def describe(self) -> dict:
        return {"format": CHECKPOINT_FORMAT, "kind": "cvae", "config": asdict(self.cfg), "tokens": self.tokens,
                "dim": self.dim, "history_len": self.history_len, "horizon_len": self.horizon_len,
                "action_low": self.actions.low.tolist(), "action_high": self.actions.high.tolist()}

    def save(self, path, **extra) -> None:
        """Self-describing checkpoint (architecture, shapes, normaliser bounds, weights, extra), atomic."""
        save_checkpoint(self, path, **extra)


def load_cvae(path, map_location="cpu") -> CVAE:
    """Rebuild a CVAE from `CVAE.save`'s file (eval mode). FileNotFoundError when missing,
    CheckpointError (a ValueError) when corrupt or not a CVAE checkpoint."""
    hint = "run stage 04 (make train_cvae)"
    model = load_checkpoint(path, lambda p: CVAE(CVAEConfig(**p["config"]), p["tokens"], p["dim"], p["history_len"],
                                                 p["horizon_len"], p["action_low"], p["action_high"]),
                            "CVAE", kind="cvae", missing_hint=hint, corrupt_hint=hint, map_location=map_location)
    return model.eval()


class CVAEProposer(HistorySampler):
    """K chunks from the CVAE prior at `temperature` (candidate 0 the prior's mode when `include_mean`)."""

    def __init__(self, cvae: CVAE, history_len: int, temperature: float = 1.0, include_mean: bool = False):
        super().__init__(history_len)
        self.cvae, self.temperature, self.include_mean = cvae, temperature, include_mean

    def sample(self, z_now: torch.Tensor, a: torch.Tensor, k: int, generators: list) -> torch.Tensor:
        return self.cvae.sample(z_now, a, k, include_mean=self.include_mean, temperature=self.temperature,
                                generator=generators)
