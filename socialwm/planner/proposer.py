"""What the sampling proposers share (CVAE, Diffusion Policy): K chunks drawn from a model conditioned
on the current latent and the last T-1 actions, one generator per episode."""
from __future__ import annotations

import torch


class HistorySampler:
    """The planner's Proposer interface (socialwm.planner.social_wm) over `sample`. An episode's state is
    its generator (None: torch's global RNG). Subclasses implement
    `sample(z_now (B, M, D), a (B, <=T-1, 3), k, generators) -> (B, k, H, 3)` in physical units."""

    def __init__(self, history_len: int):
        self.n_actions = max(history_len - 1, 0)
        self.state = None

    def sample(self, z_now: torch.Tensor, a: torch.Tensor, k: int, generators: list) -> torch.Tensor:
        raise NotImplementedError

    def start(self, rng: torch.Generator | None) -> torch.Generator | None:
        """An episode's state: the generator its draws come from."""
        return rng

    def reset(self) -> None:
        """A new episode of `propose` (draws from torch's global RNG)."""
        self.state = self.start(None)

    def propose_batch(self, states: list, z_now: torch.Tensor, a_hist: torch.Tensor, k: int,
                      score_fn=None) -> torch.Tensor:
        """z_now (B, M, D), a_hist (B, t, 3) physical (NaN rows = before the episode start) -> (B, k, H, 3)
        physical units, episode b's draws from states[b] (score_fn unused)."""
        a = a_hist[:, max(0, a_hist.shape[1] - self.n_actions):] if self.n_actions else a_hist[:, :0]
        return self.sample(z_now, a, k, list(states))

    def propose(self, z_hist: torch.Tensor, a_hist: torch.Tensor, k: int, score_fn=None) -> torch.Tensor:
        """z_hist (Tc, M, D), a_hist (Tc-1, 3) physical units -> (k, H, 3) physical units: one episode."""
        return self.propose_batch([self.state], z_hist[-1:], a_hist[None], k)[0]
