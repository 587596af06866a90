"""Diffusion Policy trajectory proposer (the planners ablation, paper Table "planners").

Like the CVAE, goal-independent: it proposes K plausible H-step action chunks from what the robot
has seen and done, and the planner's world model judges them afterwards.

Condition c_t: the CVAE's (socialwm.cvae.model): the current latent z_t (M, D) layer-normalised
per token and flattened, with the last T-1 nominal actions (normalised, zero-padded before the
episode start, a valid flag per step), through an MLP -> c (cond_dim,).

Denoiser: a 1-D conditional UNet over the chunk (3 channels x H steps), as in Diffusion Policy's
ConditionalUnet1D: residual blocks of two (Conv1d -> GroupNorm -> Mish) with FiLM (per-channel
scale and bias) from [sinusoidal step embedding -> MLP, c]; two blocks per level, stride-2
down-/up-sampling between levels with skip connections, two middle blocks. H is right-padded
(replicating the last step) to a multiple of 2^(levels-1) and cropped back, so H = 3, 4 or 8 all
work with the same network.

Noise schedule: T = train_steps steps, 'squaredcos' (cosine alpha-bar, betas capped at 0.999) or
'linear'. Training: x_t = sqrt(abar_t) x_0 + sqrt(1 - abar_t) eps, t uniform, MSE on eps (or x_0).
Sampling: deterministic DDIM (eta = 0) over `inference_steps` trailing-spaced steps
(T-1, ..., down to abar = 1), the predicted x_0 clipped to [-1, 1] at each step.

Units. Chunks and histories enter and leave the public methods in physical body-frame units
(fwd [m], lat [m], yaw [rad] per step); inside, the world model's `ActionNormalizer` maps each axis's
bounds onto [-1, 1], where the diffusion lives (the policy owns normalisation, the UNet does not).
"""
from __future__ import annotations

import math
from dataclasses import asdict

import torch
import torch.nn.functional as F
from torch import nn

from socialwm.checkpoints import load_checkpoint, save_checkpoint
from socialwm.cvae.model import CVAE, mlp, randn_rows
from socialwm.diffusion.config import DiffusionConfig
from socialwm.planner.proposer import HistorySampler
from socialwm.wm.model import DEFAULT_ACTION_HIGH, DEFAULT_ACTION_LOW, ActionNormalizer

CHECKPOINT_FORMAT = 1
ACTION_DIM = 3


# ---- noise schedule ------------------------------------------------------------------------------
def make_betas(schedule: str, steps: int) -> torch.Tensor:
    """(steps,) float64 betas of the 'squaredcos' (Nichol & Dhariwal 2021, s = 0.008) or 'linear' schedule
    (DDPM's 1e-4 .. 0.02 at T = 1000, scaled by 1000 / T as in Nichol & Dhariwal, so any T ends near pure noise)."""
    if schedule == "linear":
        scale = 1000.0 / steps
        return torch.linspace(1e-4 * scale, 0.02 * scale, steps, dtype=torch.float64).clamp(max=0.999)
    if schedule != "squaredcos":
        raise ValueError(f"beta schedule must be 'squaredcos' or 'linear', got {schedule!r}")
    abar = lambda u: math.cos((u + 0.008) / 1.008 * math.pi / 2) ** 2
    return torch.tensor([min(1 - abar((i + 1) / steps) / abar(i / steps), 0.999) for i in range(steps)],
                        dtype=torch.float64)


def ddim_timesteps(train_steps: int, inference_steps: int) -> list[int]:
    """Trailing spacing: `inference_steps` decreasing timesteps from T-1 (pure noise) down."""
    ratio = train_steps / inference_steps
    return [int(round(train_steps - i * ratio)) - 1 for i in range(inference_steps)]


# ---- the network ---------------------------------------------------------------------------------
class SinusoidalEmbedding(nn.Module):
    """Diffusion step t (B,) -> (B, dim): [sin, cos] of t at geometrically spaced frequencies."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, device=t.device) / max(half - 1, 1))
        arg = t.float()[:, None] * freqs[None]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class ConvBlock(nn.Module):
    """Conv1d (same length) -> GroupNorm -> Mish over (B, C, L)."""

    def __init__(self, c_in: int, c_out: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.net = nn.Sequential(nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2),
                                 nn.GroupNorm(n_groups, c_out), nn.Mish())

    def forward(self, x):
        return self.net(x)


class ResidualBlock(nn.Module):
    """Two ConvBlocks, the first's output FiLM-modulated by the global condition, plus a residual."""

    def __init__(self, c_in: int, c_out: int, cond_dim: int, kernel_size: int, n_groups: int):
        super().__init__()
        self.conv1 = ConvBlock(c_in, c_out, kernel_size, n_groups)
        self.conv2 = ConvBlock(c_out, c_out, kernel_size, n_groups)
        self.film = nn.Sequential(nn.Mish(), nn.Linear(cond_dim, 2 * c_out))
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        scale, bias = self.film(cond)[..., None].chunk(2, dim=1)
        return self.conv2(self.conv1(x) * scale + bias) + self.skip(x)


class ConditionalUNet1D(nn.Module):
    """Denoiser eps_theta(x_t, t, c): x (B, H, 3) noisy normalised chunk, t (B,) int steps,
    c (B, cond_dim) condition -> (B, H, 3) predicted noise (or clean chunk)."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        k, g, te = cfg.kernel_size, cfg.n_groups, cfg.time_emb_dim
        self.levels = len(cfg.channels)
        self.time_mlp = nn.Sequential(SinusoidalEmbedding(te), nn.Linear(te, 4 * te), nn.Mish(), nn.Linear(4 * te, te))
        cd = te + cfg.cond_dim
        widths = (ACTION_DIM,) + cfg.channels
        self.down = nn.ModuleList()
        for i in range(self.levels):
            last = i == self.levels - 1
            self.down.append(nn.ModuleList([
                ResidualBlock(widths[i], widths[i + 1], cd, k, g),
                ResidualBlock(widths[i + 1], widths[i + 1], cd, k, g),
                nn.Identity() if last else nn.Conv1d(widths[i + 1], widths[i + 1], 3, stride=2, padding=1)]))
        c_mid = cfg.channels[-1]
        self.mid = nn.ModuleList([ResidualBlock(c_mid, c_mid, cd, k, g), ResidualBlock(c_mid, c_mid, cd, k, g)])
        self.up = nn.ModuleList()
        for i in reversed(range(self.levels - 1)):          # back up to level 0, concatenating the skips
            c_skip, c_deep = cfg.channels[i], cfg.channels[i + 1]
            self.up.append(nn.ModuleList([
                nn.ConvTranspose1d(c_deep, c_deep, 4, stride=2, padding=1),
                ResidualBlock(c_deep + c_skip, c_skip, cd, k, g), ResidualBlock(c_skip, c_skip, cd, k, g)]))
        self.head = nn.Sequential(ConvBlock(cfg.channels[0], cfg.channels[0], k, g),
                                  nn.Conv1d(cfg.channels[0], ACTION_DIM, 1))

    def forward(self, x: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        h_len = x.shape[1]
        mult = 2 ** (self.levels - 1)
        padded = -(-h_len // mult) * mult
        x = x.transpose(1, 2)                                                       # (B, 3, H)
        if padded != h_len:
            x = F.pad(x, (0, padded - h_len), mode="replicate")
        g = torch.cat([self.time_mlp(t), cond], dim=-1)
        skips = []
        for block1, block2, down in self.down:
            x = block2(block1(x, g), g)
            skips.append(x)
            x = down(x)
        skips.pop()                                                                 # the deepest level has no up path
        for block in self.mid:
            x = block(x, g)
        for upsample, block1, block2 in self.up:
            x = block2(block1(torch.cat([upsample(x), skips.pop()], dim=1), g), g)
        return self.head(x)[..., :h_len].transpose(1, 2)


class ConditionEncoder(nn.Module):
    """The CVAE's condition: z_t (B, M, D) + a_hist (B, t<=T-1, 3) physical -> c (B, cond_dim)."""

    history_features = CVAE.history_features    # the same padding, normalisation and valid flags as the CVAE

    def __init__(self, tokens: int, dim: int, n_hist: int, out_dim: int, layers: int, actions: ActionNormalizer):
        super().__init__()
        self.tokens, self.dim, self.n_hist, self.actions = tokens, dim, n_hist, actions
        self.token_norm = nn.LayerNorm(dim)
        self.net = nn.Sequential(mlp(tokens * dim + 4 * n_hist, out_dim, out_dim, layers, 0.0), nn.GELU())

    def forward(self, z_t: torch.Tensor, a_hist: torch.Tensor) -> torch.Tensor:
        if z_t.shape[1:] != (self.tokens, self.dim):
            raise ValueError(f"DiffusionPolicy expects z_t of shape (B, {self.tokens}, {self.dim}), "
                             f"got {tuple(z_t.shape)}")
        h = self.token_norm(z_t.float()).flatten(1)
        return self.net(torch.cat([h, self.history_features(a_hist.to(h.dtype)).flatten(1)], dim=-1))


# ---- the policy ----------------------------------------------------------------------------------
class DiffusionPolicy(nn.Module):
    """Conditional denoising diffusion over H-step action chunks, with its schedule and DDIM sampler.

    tokens / dim: M and D of the world model's latents; history_len: the world model's T (the
    condition holds T-1 past actions); horizon_len: H; action_low / action_high: the world model's
    per-axis command bounds (fwd, lat [m], yaw [rad]).
    """

    def __init__(self, cfg: DiffusionConfig, tokens: int, dim: int, history_len: int, horizon_len: int,
                 action_low=DEFAULT_ACTION_LOW, action_high=DEFAULT_ACTION_HIGH):
        super().__init__()
        if min(tokens, dim, history_len, horizon_len) < 1:
            raise ValueError(f"DiffusionPolicy needs tokens, dim, history_len, horizon_len >= 1, got "
                             f"{tokens}, {dim}, {history_len}, {horizon_len}")
        self.cfg, self.tokens, self.dim = cfg, tokens, dim
        self.history_len, self.horizon_len = history_len, horizon_len
        self.condition = ConditionEncoder(tokens, dim, history_len - 1, cfg.cond_dim, cfg.cond_layers,
                                          ActionNormalizer(action_low, action_high))
        self.denoiser = ConditionalUNet1D(cfg)
        abar = torch.cumprod(1.0 - make_betas(cfg.beta_schedule, cfg.train_steps), dim=0)
        self.register_buffer("alphas_cumprod", abar.float(), persistent=False)   # rebuilt from cfg, not saved

    @property
    def actions(self) -> ActionNormalizer:
        """Physical <-> [-1, 1] action units (the world model's bounds)."""
        return self.condition.actions

    # ---- training ----------------------------------------------------------------------------
    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """q(x_t | x_0): x0, noise (B, H, 3), t (B,) -> x_t."""
        abar = self.alphas_cumprod[t][:, None, None]
        return abar.sqrt() * x0 + (1 - abar).sqrt() * noise

    def forward(self, z_t: torch.Tensor, a_hist: torch.Tensor, chunk: torch.Tensor,
                generator: torch.Generator | None = None) -> dict:
        """Denoising loss on a batch: z_t (B, M, D), a_hist (B, T-1, 3), chunk (B, H, 3) physical.
        Returns loss (MSE of the prediction target, per element) and x0_l1 (per-element L1 of the
        implied clean chunk, normalised units); batch means."""
        c = self.condition(z_t, a_hist)
        x0 = self.actions.normalize(chunk.to(c.dtype)).clamp(-1, 1)
        b = x0.shape[0]
        noise = torch.randn(x0.shape, generator=generator, device=x0.device)
        t = torch.randint(0, self.cfg.train_steps, (b,), generator=generator, device=x0.device)
        x_t = self.add_noise(x0, noise, t)
        out = self.denoiser(x_t, t, c)
        target = noise if self.cfg.prediction == "epsilon" else x0
        x0_hat, _ = self._x0_and_eps(x_t, out, self.alphas_cumprod[t][:, None, None])
        return {"loss": F.mse_loss(out, target), "x0_l1": (x0_hat.clamp(-1, 1) - x0).abs().mean()}

    # ---- inference ---------------------------------------------------------------------------
    def _x0_and_eps(self, x: torch.Tensor, out: torch.Tensor, abar: torch.Tensor):
        if self.cfg.prediction == "epsilon":
            x0 = (x - (1 - abar).sqrt() * out) / abar.sqrt()
        else:
            x0 = out
        if self.cfg.clip_sample:
            x0 = x0.clamp(-1.0, 1.0)
        return x0, (x - abar.sqrt() * x0) / (1 - abar).sqrt()

    @torch.no_grad()
    def sample(self, z_t: torch.Tensor, a_hist: torch.Tensor, k: int, generator: torch.Generator | None = None,
               steps: int | None = None) -> torch.Tensor:
        """K candidate chunks per context, all in one batch, by deterministic DDIM (eta = 0).

        z_t (B, M, D) current latents (`WorldModel.encode`); a_hist (B, t<=T-1, 3) past nominal actions,
        physical (NaN rows or t < T-1 = before the episode start); k candidates from k initial noises
        (drawn from `generator`, on z_t's device, or torch's global RNG; a list of B generators: one per
        context, `randn_rows`); steps: DDIM steps (default cfg.inference_steps). Returns (B, k, H, 3)
        physical units, clipped to the action bounds."""
        c = self.condition(z_t, a_hist)
        b = c.shape[0]
        c = c[:, None].expand(b, k, c.shape[-1]).reshape(b * k, -1)
        per_row = isinstance(generator, (list, tuple))
        x = randn_rows((k, self.horizon_len, ACTION_DIM) if per_row else (b * k, self.horizon_len, ACTION_DIM),
                       generator, c.device).reshape(b * k, self.horizon_len, ACTION_DIM)
        timesteps = ddim_timesteps(self.cfg.train_steps, steps or self.cfg.inference_steps)
        for i, t in enumerate(timesteps):
            abar = self.alphas_cumprod[t]
            out = self.denoiser(x, torch.full((b * k,), t, device=c.device, dtype=torch.long), c)
            x0, eps = self._x0_and_eps(x, out, abar)
            abar_prev = self.alphas_cumprod[timesteps[i + 1]] if i + 1 < len(timesteps) else abar.new_tensor(1.0)
            x = abar_prev.sqrt() * x0 + (1 - abar_prev).sqrt() * eps
        return self.actions.denormalize(x.clamp(-1.0, 1.0)).view(b, k, self.horizon_len, ACTION_DIM)

    # ---- checkpoints -------------------------------------------------------------------------
    def describe(self) -> dict:
        return {"format": CHECKPOINT_FORMAT, "kind": "diffusion", "config": asdict(self.cfg), "tokens": self.tokens,
                "dim": self.dim, "history_len": self.history_len, "horizon_len": self.horizon_len,
                "action_low": self.actions.low.tolist(), "action_high": self.actions.high.tolist()}

    def save(self, path, **extra) -> None:
        """Self-describing checkpoint (architecture, shapes, normaliser bounds, weights, extra), atomic."""
        save_checkpoint(self, path, **extra)


def load_diffusion(path, map_location="cpu") -> DiffusionPolicy:
    """Rebuild a DiffusionPolicy from `DiffusionPolicy.save`'s file (eval mode). FileNotFoundError when
    missing, CheckpointError (a ValueError, socialwm.checkpoints') when corrupt or not a diffusion checkpoint."""
    model = load_checkpoint(
        path, lambda p: DiffusionPolicy(DiffusionConfig(**p["config"]), p["tokens"], p["dim"], p["history_len"],
                                        p["horizon_len"], p["action_low"], p["action_high"]),
        "Diffusion Policy", kind="diffusion", map_location=map_location,
        missing_hint="train it first (socialwm.diffusion.train.train_diffusion, the planners ablation stage)",
        corrupt_hint="retrain it (the planners ablation stage)")
    return model.eval()


class DiffusionProposer(HistorySampler):
    """K chunks from the Diffusion Policy; steps: DDIM steps (None = the model's)."""

    def __init__(self, model: DiffusionPolicy, history_len: int, steps: int | None = None):
        super().__init__(history_len)
        self.model, self.steps = model.eval(), steps

    def sample(self, z_now: torch.Tensor, a: torch.Tensor, k: int, generators: list) -> torch.Tensor:
        return self.model.sample(z_now, a, k, generator=generators, steps=self.steps)
