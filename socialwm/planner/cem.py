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
proposer knows neither. An episode's state (`CEMState`: its plan and its torch.Generator, seeded
from the config's seed and a draw of the episode's generator) is its own, so B episodes optimised in
lockstep (`propose_batch`: one score_fn call per iteration for all B x N samples) draw what each would
draw alone.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch

from socialwm.planner.config import CEMConfig
from socialwm.wm.model import DEFAULT_ACTION_HIGH, DEFAULT_ACTION_LOW, ActionNormalizer

ScoreFn = Callable[[torch.Tensor], torch.Tensor]


@dataclass
class CEMState:
    """One episode's CEM state: generator (its noise), plan_norm (H, 3) the last step's final mean,
    normalised (None after the start), last_costs (k,) the costs of the chunks last returned."""

    generator: torch.Generator
    plan_norm: torch.Tensor | None = None
    last_costs: torch.Tensor | None = None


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
        self.state = CEMState(torch.Generator().manual_seed(cfg.seed))     # the episode of `propose`

    @classmethod
    def for_world_model(cls, cfg: CEMConfig, wm) -> "CEMProposer":
        """The proposer with the world model's H and action bounds."""
        return cls(cfg, wm.cfg.horizon_len, wm.actions.low.tolist(), wm.actions.high.tolist())

    @property
    def plan_norm(self) -> torch.Tensor | None:
        return self.state.plan_norm

    @property
    def last_costs(self) -> torch.Tensor | None:
        return self.state.last_costs

    def start(self, rng: torch.Generator | None = None, seed: int | None = None) -> CEMState:
        """An episode's state, its generator seeded from `seed`, or else from the config's seed and a
        draw of `rng` (None: torch's global RNG)."""
        if seed is None:
            seed = self.cfg.seed * 1_000_003 + int(torch.randint(0, 2 ** 31 - 1, (), generator=rng))
        return CEMState(torch.Generator().manual_seed(int(seed) % (2 ** 63)))

    def reset(self, seed: int | None = None) -> None:
        """A new episode of `propose`: forget the plan; reseed from `seed` or torch's global RNG (`start`)."""
        self.state = self.start(None, seed)

    def initial_mean(self, state: CEMState | None = None) -> torch.Tensor:
        """(H, 3) normalised: the previous plan of `state` (default: `propose`'s episode) shifted one
        step earlier (last step 0), or zeros."""
        state = state or self.state
        mean = torch.zeros(self.horizon_len, 3)
        if self.cfg.warm_start and state.plan_norm is not None:
            mean[:-1] = state.plan_norm[1:]
        return mean

    @torch.no_grad()
    def propose_batch(self, states: list[CEMState], z_now: torch.Tensor, a_hist: torch.Tensor, k: int,
                      score_fn: ScoreFn) -> torch.Tensor:
        """B episodes in lockstep: z_now (B, M, D), a_hist (B, t, 3) (unused: the score_fn holds the
        context); score_fn: chunks (B, N, H, 3) physical -> (B, N) cost, lower = better. Returns each
        episode's k cheapest chunks of the last iteration (B, k, H, 3), physical units, within the action
        bounds, cheapest first; their costs in each state's `last_costs`. Costs that are NaN count as +inf."""
        cfg, h, b = self.cfg, self.horizon_len, len(states)
        if not 1 <= k <= cfg.samples:
            raise ValueError(f"CEM: k={k} candidates requested, must be in 1..samples={cfg.samples}")
        device = z_now.device
        actions = self.actions.to(device)
        means = [self.initial_mean(s) for s in states]
        stds = [torch.full((h, 3), cfg.init_std) for _ in states]
        for it in range(cfg.iterations):
            cand = []
            for s, mean, std in zip(states, means, stds):
                noise = torch.randn(cfg.samples, h, 3, generator=s.generator)
                noise[0] = 0.0                                                  # the current mean itself
                cand.append((mean + std * noise).clamp(-1.0, 1.0))              # (N, H, 3) normalised
            cand = torch.stack(cand)                                            # (B, N, H, 3)
            cost = score_fn(actions.denormalize(cand.to(device)))
            if cost.shape != (b, cfg.samples):
                raise ValueError(f"CEM: score_fn must return ({cfg.samples},) costs per episode, "
                                 f"got {tuple(cost.shape)}")
            cost = torch.nan_to_num(cost.detach().float().cpu(), nan=float("inf"))
            order = torch.argsort(cost, dim=1, stable=True)
            if it == cfg.iterations - 1:
                break
            for i in range(b):
                elite = cand[i, order[i, :cfg.elites]]
                new_mean = elite.mean(0)
                new_std = elite.std(0, correction=0) if cfg.elites > 1 else torch.zeros_like(new_mean)
                means[i] = cfg.momentum * means[i] + (1 - cfg.momentum) * new_mean
                stds[i] = (cfg.momentum * stds[i] + (1 - cfg.momentum) * new_std).clamp_min(cfg.min_std)
        best = order[:, :k]
        for i, s in enumerate(states):
            s.plan_norm = cand[i, order[i, :cfg.elites]].mean(0)                # the warm start of the next step
            s.last_costs = cost[i, best[i]]
        return actions.denormalize(torch.stack([cand[i, best[i]] for i in range(b)]).to(device))

    def propose(self, z_hist: torch.Tensor, a_hist: torch.Tensor, k: int, score_fn: ScoreFn) -> torch.Tensor:
        """One episode: z_hist (Tc, M, D), a_hist (Tc-1, 3); score_fn: chunks (N, H, 3) physical -> (N,)
        cost. Returns its k cheapest chunks (k, H, 3) (`propose_batch`)."""
        return self.propose_batch([self.state], z_hist[-1:], a_hist[None], k, lambda c: score_fn(c[0])[None])[0]
