"""The safety-aware latent world model (paper section 3.3-3.4): projector, predictor, ID head.

Vocabulary (as LeWM): `encode` frozen tokens into latents, `predict` the next latent of every
frame of a history, `rollout` a future from a context and an action chunk. On top of it the
realizable inverse dynamics `inverse(z_t, z_next)` (eq. 4) and the planner's `residual`
||a - I(z_t, z_next - z_t)||_xy (eq. 7).

Units. Actions enter and leave the public methods in physical body-frame units
(fwd [m], lat [m], yaw [rad] per step). Inside, the model's `ActionNormalizer` maps each axis's
bounds onto [-1, 1]; the ID head's Gaussian lives in that normalised space, and `residual` is
measured there too (so the fwd and lat axes count alike and one threshold fits any robot).

Conditioning. The predictor is a transformer over T frames x M tokens, causal across frames
(every token of frame t sees all tokens of frames <= t). Nominal actions enter through
AdaLN-zero (LeWM, DiT): each block's LayerNorms are shifted and scaled, and its residual branches
gated, by a function of the frame's action embedding, zero-initialised so that training starts
from an unconditioned, identity-like predictor. We prefer it to DINO-WM's concatenation because
the action then acts on every layer rather than only entering at the input, with no extra
width, and the zero init keeps the early training stable. `conditioning: concat` is available
for comparison. The predictor outputs a residual (z_hat_{t+1} = z_t + delta, delta's last layer
zero-initialised): it starts exactly at the copy-the-last-latent baseline and learns the change.
"""
from __future__ import annotations

import math
from dataclasses import asdict

import torch
import torch.nn.functional as F
from torch import nn

from socialwm.checkpoints import load_checkpoint, save_checkpoint
from socialwm.sim.config import RobotConfig
from socialwm.wm.config import WorldModelConfig

CHECKPOINT_FORMAT = 1
# the default robot's command bounds (fwd, lat [m], yaw [rad]), for models built without a robot config
DEFAULT_ACTION_LOW, DEFAULT_ACTION_HIGH = RobotConfig().action_low, RobotConfig().action_high
LOG_VAR_MIN, LOG_VAR_MAX = -9.0, 4.0        # ID head's log-variance range (normalised units)


class ActionNormalizer(nn.Module):
    """Maps body-frame actions (..., 3) between physical units and [-1, 1] per axis."""

    def __init__(self, low, high):
        super().__init__()
        low, high = torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)
        if low.shape != (3,) or high.shape != (3,) or not bool((high > low).all()):
            raise ValueError(f"action bounds must be 3 values each with high > low, got {low.tolist()} {high.tolist()}")
        self.register_buffer("low", low)
        self.register_buffer("high", high)

    @property
    def half_range(self) -> torch.Tensor:
        return (self.high - self.low) / 2

    def normalize(self, a: torch.Tensor) -> torch.Tensor:
        return (a - self.low) / self.half_range - 1.0

    def denormalize(self, a_norm: torch.Tensor) -> torch.Tensor:
        return (a_norm + 1.0) * self.half_range + self.low


class Projector(nn.Module):
    """Frozen tokens (..., M_c, C) -> latents (..., M, D): grid-pool M_c to M, then a per-token MLP."""

    def __init__(self, token_dim: int, cache_tokens: int, tokens: int, dim: int):
        super().__init__()
        self.grid_in, self.grid_out = math.isqrt(cache_tokens), math.isqrt(tokens)
        if cache_tokens != tokens and (self.grid_in ** 2 != cache_tokens or self.grid_in % self.grid_out):
            raise ValueError(f"cannot pool {cache_tokens} cached tokens to {tokens}: need square grids, "
                             f"the cached side a multiple of the model's")
        self.net = nn.Sequential(nn.LayerNorm(token_dim), nn.Linear(token_dim, 2 * dim), nn.GELU(),
                                 nn.Linear(2 * dim, dim))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        if self.grid_in != self.grid_out:
            lead, c = tokens.shape[:-2], tokens.shape[-1]
            k = self.grid_in // self.grid_out
            x = tokens.reshape(-1, self.grid_out, k, self.grid_out, k, c).mean(dim=(2, 4))
            tokens = x.reshape(*lead, self.grid_out ** 2, c)
        return self.net(tokens)


def modulate(x, shift, scale):
    """x (B, T*M, D) modulated per frame by shift / scale (B, T, D)."""
    b, t = shift.shape[:2]
    x = x.view(b, t, -1, x.shape[-1])
    return (x * (1 + scale[:, :, None]) + shift[:, :, None]).view(b, -1, x.shape[-1])


def gate(g, y):
    """Residual branch y (B, T*M, D) scaled per frame by g (B, T, D)."""
    b, t = g.shape[:2]
    return (g[:, :, None] * y.view(b, t, -1, y.shape[-1])).view_as(y)


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int, dropout: float):
        super().__init__()
        self.heads, self.dropout = heads, dropout
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x, mask):
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=self.dropout if self.training else 0.0)
        return self.proj(y.transpose(1, 2).reshape(b, n, d))


class MLP(nn.Module):
    def __init__(self, dim: int, ratio: float, dropout: float):
        super().__init__()
        hidden = int(dim * ratio)
        self.net = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim), nn.Dropout(dropout))

    def forward(self, x):
        return self.net(x)


class Block(nn.Module):
    """Pre-LN transformer block; with `adaln`, LayerNorms and residual gates follow the condition c."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, dropout: float, adaln: bool):
        super().__init__()
        self.adaln = adaln
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=not adaln)
        self.attn = Attention(dim, heads, dropout)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=not adaln)
        self.mlp = MLP(dim, mlp_ratio, dropout)
        if adaln:
            self.modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
            nn.init.zeros_(self.modulation[1].weight)
            nn.init.zeros_(self.modulation[1].bias)

    def forward(self, x, mask, c=None):
        """x (B, T*M, D) tokens, mask (T*M, T*M) bool, c (B, T, D) per-frame condition (adaln only)."""
        if not self.adaln:
            x = x + self.attn(self.norm1(x), mask)
            return x + self.mlp(self.norm2(x))
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(c).chunk(6, dim=-1)
        x = x + gate(gate1, self.attn(modulate(self.norm1(x), shift1, scale1), mask))
        return x + gate(gate2, self.mlp(modulate(self.norm2(x), shift2, scale2)))


class Predictor(nn.Module):
    """F_phi (eq. 2): z (B, T, M, D) and normalised actions (B, T, 3) -> z_hat_{t+1} (B, T, M, D)."""

    def __init__(self, cfg: WorldModelConfig):
        super().__init__()
        d, self.cfg = cfg.dim, cfg
        self.adaln = cfg.conditioning == "adaln_zero"
        self.action_emb = nn.Sequential(nn.Linear(3, cfg.action_emb_dim), nn.SiLU(),
                                        nn.Linear(cfg.action_emb_dim, d if self.adaln else cfg.action_emb_dim))
        if not self.adaln:
            self.in_proj = nn.Linear(d + cfg.action_emb_dim, d)
        self.frame_pos = nn.Parameter(torch.zeros(cfg.history_len, d))
        self.token_pos = nn.Parameter(torch.zeros(cfg.tokens, d))
        nn.init.normal_(self.frame_pos, std=0.02)
        nn.init.normal_(self.token_pos, std=0.02)
        self.blocks = nn.ModuleList(Block(d, cfg.heads, cfg.mlp_ratio, cfg.dropout, self.adaln)
                                    for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(d, elementwise_affine=not self.adaln)
        if self.adaln:
            self.final_modulation = nn.Sequential(nn.SiLU(), nn.Linear(d, 2 * d))
            nn.init.zeros_(self.final_modulation[1].weight)
            nn.init.zeros_(self.final_modulation[1].bias)
        self.head = nn.Linear(d, d)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)
        self._masks: dict = {}

    def causal_mask(self, frames: int, device) -> torch.Tensor:
        """(T*M, T*M) bool: a token of frame t may attend to every token of frames <= t."""
        key = (frames, str(device))
        if key not in self._masks:
            frame_of = torch.arange(frames, device=device).repeat_interleave(self.cfg.tokens)
            self._masks[key] = frame_of[:, None] >= frame_of[None, :]
        return self._masks[key]

    def forward(self, z: torch.Tensor, a_norm: torch.Tensor) -> torch.Tensor:
        b, t, m, d = z.shape
        if t > self.cfg.history_len or m != self.cfg.tokens:
            raise ValueError(f"predictor takes at most T={self.cfg.history_len} frames of M={self.cfg.tokens} "
                             f"tokens, got {t} x {m}")
        emb = self.action_emb(a_norm)                                      # (B, T, D or E)
        x = z + self.frame_pos[:t, None, :] + self.token_pos[None, :, :]
        c = emb if self.adaln else None                                   # (B, T, D) per-frame condition
        if not self.adaln:
            x = self.in_proj(torch.cat([x, emb[:, :, None, :].expand(b, t, m, emb.shape[-1])], dim=-1))
        x = x.reshape(b, t * m, d)
        mask = self.causal_mask(t, z.device)
        for block in self.blocks:
            x = block(x, mask, c)
        x = self.norm(x)
        if self.adaln:
            shift, scale = self.final_modulation(c).chunk(2, dim=-1)
            x = modulate(x, shift, scale)
        return z + self.head(x).reshape(b, t, m, d)


class InverseDynamics(nn.Module):
    """I_psi (eq. 4): (z_t, m_t = z_{t+1} - z_t), each (..., M, D) -> Gaussian (mean, log_var) (..., 3),
    normalised action units. Per-token features keep their place (the flatten keeps where in the
    view a pedestrian is), then an MLP reads the whole frame."""

    def __init__(self, cfg: WorldModelConfig):
        super().__init__()
        self.token = nn.Sequential(nn.Linear(2 * cfg.dim, cfg.id_token_dim), nn.GELU())
        self.net = nn.Sequential(nn.Linear(cfg.tokens * cfg.id_token_dim, cfg.id_hidden), nn.GELU(),
                                 nn.Linear(cfg.id_hidden, cfg.id_hidden), nn.GELU(), nn.Linear(cfg.id_hidden, 6))

    def forward(self, z_t: torch.Tensor, motion: torch.Tensor):
        h = self.token(torch.cat([z_t, motion], dim=-1)).flatten(-2)
        mean, raw = self.net(h).chunk(2, dim=-1)
        log_var = LOG_VAR_MIN + (LOG_VAR_MAX - LOG_VAR_MIN) * torch.sigmoid(raw)  # bounded, smooth
        return mean, log_var


class WorldModel(nn.Module):
    """Projector + predictor + realizable inverse dynamics, with the action normaliser it owns.

    token_dim: C of the frozen encoder features; cache_tokens: M_c tokens per cached frame;
    action_low / action_high: per-axis bounds (fwd, lat [m], yaw [rad]) of the robot's commands.
    """

    def __init__(self, cfg: WorldModelConfig, token_dim: int, cache_tokens: int | None = None,
                 action_low=DEFAULT_ACTION_LOW, action_high=DEFAULT_ACTION_HIGH):
        super().__init__()
        self.cfg, self.token_dim = cfg, token_dim
        self.cache_tokens = cache_tokens or cfg.tokens
        self.actions = ActionNormalizer(action_low, action_high)
        self.projector = Projector(token_dim, self.cache_tokens, cfg.tokens, cfg.dim)
        self.predictor = Predictor(cfg)
        self.inverse_dynamics = InverseDynamics(cfg)

    # ---- world model -----------------------------------------------------------------------
    def encode(self, tokens: torch.Tensor) -> torch.Tensor:
        """Frozen encoder tokens (..., M_c, C) (e.g. (B, T, M_c, C)) -> latents z (..., M, D)."""
        return self.projector(tokens.to(self.predictor.head.weight.dtype))

    def predict(self, z: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """z (B, T, M, D) latents of frames t-T+1..t, actions (B, T, 3) nominal commands issued at those
        frames (physical units) -> (B, T, M, D): entry i predicts the latent of frame i+1 from frames <= i."""
        return self.predictor(z, self.actions.normalize(actions))

    def rollout(self, z_ctx: torch.Tensor, a_ctx: torch.Tensor, a_future: torch.Tensor) -> torch.Tensor:
        """Imagine the future of an action chunk, open loop.

        z_ctx (B, Tc, M, D): latents of the last Tc >= 1 observed frames (the last is 'now');
        a_ctx (B, Tc-1, 3): the actions executed between those frames;
        a_future (B, H, 3): the candidate chunk, a_future[:, 0] issued at the current frame.
        Returns z_future (B, H, M, D), entry k = imagined latent after a_future[:, :k+1].
        Batch K candidates by stacking them on B; histories longer than T keep the last T frames."""
        if a_ctx.shape[1] != z_ctx.shape[1] - 1:
            raise ValueError(f"a_ctx must hold Tc-1={z_ctx.shape[1] - 1} actions, got {a_ctx.shape[1]}")
        t_max = self.cfg.history_len
        z_hist, a_hist = z_ctx, torch.cat([a_ctx, a_future[:, :1]], dim=1)
        future = []
        for k in range(a_future.shape[1]):
            z_next = self.predict(z_hist[:, -t_max:], a_hist[:, -t_max:])[:, -1:]
            future.append(z_next)
            z_hist = torch.cat([z_hist, z_next], dim=1)
            if k + 1 < a_future.shape[1]:
                a_hist = torch.cat([a_hist, a_future[:, k + 1:k + 2]], dim=1)
        return torch.cat(future, dim=1)

    # ---- realizable inverse dynamics ---------------------------------------------------------
    def inverse_normalized(self, z_t: torch.Tensor, z_next: torch.Tensor):
        """(..., M, D) pair -> (mean, log_var) (..., 3) in normalised action units."""
        return self.inverse_dynamics(z_t, z_next - z_t)

    def inverse(self, z_t: torch.Tensor, z_next: torch.Tensor):
        """Realizable action of the transition z_t -> z_next, each (..., M, D): Gaussian
        (mean, log_var) (..., 3) in physical units (fwd, lat [m], yaw [rad]; log-variance of those)."""
        mean, log_var = self.inverse_normalized(z_t, z_next)
        return self.actions.denormalize(mean), log_var + 2 * torch.log(self.actions.half_range)

    def residual(self, a: torch.Tensor, z_t: torch.Tensor, z_next: torch.Tensor) -> torch.Tensor:
        """|| a - I(z_t, z_next - z_t) ||_xy (eq. 7's summand): a (..., 3) nominal actions in physical
        units, z_t / z_next (..., M, D) -> (...,) in normalised units (each axis's bound range spans 2)."""
        mean, _ = self.inverse_normalized(z_t, z_next)
        return (self.actions.normalize(a)[..., :2] - mean[..., :2]).norm(dim=-1)

    # ---- checkpoints -------------------------------------------------------------------------
    def describe(self) -> dict:
        return {"format": CHECKPOINT_FORMAT, "config": asdict(self.cfg), "token_dim": self.token_dim,
                "cache_tokens": self.cache_tokens, "action_low": self.actions.low.tolist(),
                "action_high": self.actions.high.tolist()}

    def save(self, path, **extra) -> None:
        """Self-describing checkpoint: architecture, normaliser bounds, weights (+ extra metadata)."""
        save_checkpoint(self, path, **extra)


def load_world_model(path, map_location="cpu") -> WorldModel:
    """Rebuild a WorldModel from `save`'s file (eval mode)."""
    def build(payload):
        return WorldModel(WorldModelConfig(**payload["config"]), payload["token_dim"], payload["cache_tokens"],
                          payload["action_low"], payload["action_high"])

    return load_checkpoint(path, build, "world-model", missing_hint="run stage 03 (make train_wm)",
                           corrupt_hint="rerun stage 03 (make train_wm)", map_location=map_location).eval()
