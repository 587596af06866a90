"""LeWM-style MPC proposer: the cross-entropy method over H-step action chunks (the planners ablation).

Per planning step, in the world model's normalised action space ([-1, 1] per axis):

    mean (H, 3) = the previous plan shifted by one step (its new last step 0), or 0 after reset();
    std  (H, 3) = init_std
    repeat `iterations` times:
        `samples` chunks ~ N(mean, std^2) (sample 0 = the mean itself), clipped to [-1, 1];
        cost = score_fn(chunks in physical units)           (all samples in one batch; lower = better)
        the `elites` cheapest -> new mean / std (std >= min_std; optionally mixed with the old by `momentum`)
        (not after the last iteration: `iterations` batches are scored, the world model's cost)

and the k cheapest chunks of the last iteration are returned, cheapest first, so the Social-WM
policy applies the same safety evaluation and selection to them as to the CVAE's candidates.
The caller's score_fn rolls the chunks through the world model and applies the goal cost; the
proposer knows neither. Its noise comes from its own torch.Generator, reseeded at reset() from the
config's seed and torch's global RNG (which the episode runner seeds once per episode).
"""
from __future__ import annotations

from typing import Callable

import torch

from socialwm.planner.config import CEMConfig
from socialwm.wm.model import DEFAULT_ACTION_HIGH, DEFAULT_ACTION_LOW, ActionNormalizer

ScoreFn = Callable[[torch.Tensor], torch.Tensor]


class CEMProposer:
    """MPC by the cross-entropy method (the planner's Proposer interface, socialwm.planner.social_wm);
    `propose` optimises the caller's score_fn.

    horizon_len: H (the world model's); action_low / action_high: the per-axis command bounds
    (fwd, lat [m], yaw [rad]), the world model's."""

    def __init__(self, cfg: CEMConfig, horizon_len: int, action_low=DEFAULT_ACTION_LOW,
                 action_high=DEFAULT_ACTION_HIGH):
        if horizon_len < 1:
            raise ValueError(f"CEMProposer needs horizon_len >= 1, got {horizon_len}")
        self.cfg, self.horizon_len = cfg, horizon_len
        self.actions = ActionNormalizer(action_low, action_high)
        self.generator = torch.Generator().manual_seed(cfg.seed)
        self.plan_norm = None                       # (H, 3) the last step's final mean, normalised
        self.last_costs = None                      # (k,) costs of the returned chunks

    @classmethod
    def for_world_model(cls, cfg: CEMConfig, wm) -> "CEMProposer":
        """The proposer with the world model's H and action bounds."""
        return cls(cfg, wm.cfg.horizon_len, wm.actions.low.tolist(), wm.actions.high.tolist())

    def reset(self, seed: int | None = None) -> None:
        """A new episode: forget the plan; reseed the generator from `seed`, or else from the config's
        seed and a draw of torch's global RNG (seeded per episode by the runner)."""
        self.plan_norm, self.last_costs = None, None
        if seed is None:
            seed = self.cfg.seed * 1_000_003 + int(torch.randint(0, 2 ** 31 - 1, ()))
        self.generator.manual_seed(int(seed) % (2 ** 63))

    def initial_mean(self) -> torch.Tensor:
        """(H, 3) normalised: the previous plan shifted one step earlier (last step 0), or zeros."""
        mean = torch.zeros(self.horizon_len, 3)
        if self.cfg.warm_start and self.plan_norm is not None:
            mean[:-1] = self.plan_norm[1:]
        return mean

    @torch.no_grad()
    def propose(self, z_hist: torch.Tensor, a_hist: torch.Tensor, k: int, score_fn: ScoreFn) -> torch.Tensor:
        """z_hist (Tc, M, D), a_hist (Tc-1, 3) (unused: the score_fn holds the context); score_fn:
        chunks (N, H, 3) physical -> (N,) cost, lower = better. Returns the k cheapest chunks of the last
        iteration (k, H, 3), physical units, within the action bounds, cheapest first; their costs in
        `last_costs`. Costs that are NaN count as +inf."""
        cfg, h = self.cfg, self.horizon_len
        if not 1 <= k <= cfg.samples:
            raise ValueError(f"CEM: k={k} candidates requested, must be in 1..samples={cfg.samples}")
        device = z_hist.device
        actions = self.actions.to(device)
        mean, std = self.initial_mean(), torch.full((h, 3), cfg.init_std)
        for it in range(cfg.iterations):
            noise = torch.randn(cfg.samples, h, 3, generator=self.generator)
            noise[0] = 0.0                                                      # the current mean itself
            cand = (mean + std * noise).clamp(-1.0, 1.0)                        # (N, H, 3) normalised
            cost = score_fn(actions.denormalize(cand.to(device)))
            if cost.shape != (cfg.samples,):
                raise ValueError(f"CEM: score_fn must return ({cfg.samples},) costs, got {tuple(cost.shape)}")
            cost = torch.nan_to_num(cost.detach().float().cpu(), nan=float("inf"))
            order = torch.argsort(cost, stable=True)
            if it == cfg.iterations - 1:
                break
            elite = cand[order[:cfg.elites]]
            new_mean = elite.mean(0)
            new_std = elite.std(0, correction=0) if cfg.elites > 1 else torch.zeros_like(new_mean)
            mean = cfg.momentum * mean + (1 - cfg.momentum) * new_mean
            std = (cfg.momentum * std + (1 - cfg.momentum) * new_std).clamp_min(cfg.min_std)
        best = order[:k]
        self.plan_norm = cand[order[:cfg.elites]].mean(0)                      # the warm start of the next step
        self.last_costs = cost[best]
        return actions.denormalize(cand[best].to(device))
