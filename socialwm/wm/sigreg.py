"""SIGReg: the sketched isotropic Gaussian regularizer of LeJEPA / LeWM.

Along K fresh random unit directions u_k, the projected samples x = z . u_k are compared with a
standard normal through the Epps-Pulley statistic: the weighted squared distance between their
empirical characteristic function and exp(-t^2 / 2), integrated (trapezoid rule) over knots t on
[0, t_max] with the Gaussian window w(t) = exp(-t^2 / 2):

    EP_k = N * sum_j  trap_j * w(t_j) * ( |mean_n cos(t_j x_n) - exp(-t_j^2/2)|^2 + |mean_n sin(t_j x_n)|^2 )

The loss is the mean of EP_k over directions (and over the independent groups of the input).
It is ~0 for N(0, I) samples and grows when the embedding collapses or drifts off isotropy.
Under DDP the empirical characteristic function (the batch statistic) is averaged across ranks
with a differentiable all-reduce, so every rank regularizes the global batch.
"""
from __future__ import annotations

import torch
import torch.distributed as dist
from torch import nn


def _all_reduce_mean(x: torch.Tensor) -> torch.Tensor:
    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        from torch.distributed.nn.functional import all_reduce

        return all_reduce(x, op=dist.ReduceOp.SUM) / dist.get_world_size()
    return x


class SIGReg(nn.Module):
    """Epps-Pulley statistic along `projections` random unit directions, `knots` knots on [0, t_max]."""

    def __init__(self, projections: int = 256, knots: int = 17, t_max: float = 3.0):
        super().__init__()
        self.projections = projections
        t = torch.linspace(0.0, t_max, knots)
        trap = torch.full((knots,), 2.0 * t_max / (knots - 1) / 2.0)  # trapezoid: dt inside, dt/2 at ends
        trap[1:-1] *= 2.0
        window = torch.exp(-0.5 * t.square())
        self.register_buffer("t", t, persistent=False)
        self.register_buffer("phi", window, persistent=False)  # N(0,1) characteristic function at t
        self.register_buffer("weights", trap * window, persistent=False)

    def forward(self, z: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """z (G, N, D): G independent groups of N samples in D dims -> scalar statistic (float32).

        The directions are drawn fresh each call (from `generator` when given; under DDP pass a
        generator seeded alike on every rank). Ranks must hold equal N."""
        if z.dim() == 2:
            z = z.unsqueeze(0)
        z = z.float()
        # drawn on the CPU from `generator` so that every DDP rank (same seed) uses the same directions
        directions = torch.randn(z.shape[-1], self.projections, generator=generator).to(z.device)
        directions = directions / directions.norm(dim=0, keepdim=True)
        x = z @ directions                                 # (G, N, K)
        xt = x.unsqueeze(-1) * self.t                      # (G, N, K, knots)
        cos_mean = _all_reduce_mean(xt.cos().mean(dim=1))  # (G, K, knots)
        sin_mean = _all_reduce_mean(xt.sin().mean(dim=1))
        n = z.shape[1] * (dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1)
        err = (cos_mean - self.phi).square() + sin_mean.square()
        return (err @ self.weights * n).mean()
