"""Evaluate and select (paper eq. 7-10): the safety cost, the task costs and the admissible choice.

All functions take the K candidates of one planning step in one batch.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from socialwm.kinematics import integrate_chunk


def position_cost(pose, chunks: torch.Tensor, goal_xy, field=None) -> torch.Tensor:
    """(K,): min over the chunk's steps of the distance [m] from the integrated pose to the goal (eq. 9).

    field None: the Euclidean distance (the paper's); else a geodesic distance field to the goal
    (`socialwm.sim.geodesic.Field`), looked up at each integrated position."""
    start = torch.as_tensor(pose, dtype=chunks.dtype, device=chunks.device)
    xy = integrate_chunk(chunks, start)[..., 1:, :2]
    if field is None:
        goal = torch.as_tensor(goal_xy, dtype=chunks.dtype, device=chunks.device)
        return (xy - goal).norm(dim=-1).min(dim=1).values
    points = xy.reshape(-1, 2).double().cpu().numpy()
    dist = torch.tensor([field.distance(p) for p in points], dtype=chunks.dtype, device=chunks.device)
    return dist.reshape(xy.shape[:-1]).min(dim=1).values


def image_cost(z_future: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
    """(K,): minus the max over the chunk's imagined latents (K, H, M, D) of the cosine similarity
    to the goal latent (M, D), both flattened over tokens (eq. 10)."""
    k, h = z_future.shape[:2]
    sim = F.cosine_similarity(z_future.reshape(k, h, -1), z_goal.reshape(1, 1, -1), dim=-1)
    return -sim.max(dim=1).values


SAFETY_METRICS = ("xy", "xy_whitened")


def transition_residual(wm, a: torch.Tensor, z_t: torch.Tensor, z_next: torch.Tensor,
                        metric: str = "xy") -> torch.Tensor:
    """Nominal-realizable residual of transitions (...,): 'xy' = ||a - I(z_t, z_next - z_t)||_xy in
    normalised action units (paper eq. 7, `WorldModel.residual`); 'xy_whitened' divides each axis's
    difference by the ID head's predicted standard deviation first, so that an axis the inverse
    dynamics cannot resolve (a large predicted variance) adds little."""
    if metric == "xy":
        return wm.residual(a, z_t, z_next)
    if metric != "xy_whitened":
        raise ValueError(f"safety metric must be one of {SAFETY_METRICS}, got {metric!r}")
    mean, log_var = wm.inverse_normalized(z_t, z_next)
    diff = (wm.actions.normalize(a)[..., :2] - mean[..., :2]) * torch.exp(-0.5 * log_var[..., :2])
    return diff.norm(dim=-1)


def safety_cost(wm, z_now: torch.Tensor, chunks: torch.Tensor, z_future: torch.Tensor,
                metric: str = "xy") -> torch.Tensor:
    """c_safe (K,) (eq. 7): mean over the H imagined transitions of the residual (`transition_residual`).

    z_now (M, D) the current latent (or (K, M, D), one per chunk), chunks (K, H, 3) nominal actions
    (physical units), z_future (K, H, M, D) the imagined latents after each action."""
    k = chunks.shape[0]
    z_prev = torch.cat([z_now.expand(k, *z_now.shape[-2:])[:, None], z_future[:, :-1]], dim=1)
    return transition_residual(wm, chunks, z_prev, z_future, metric).mean(dim=1)


def choose(c_safe: torch.Tensor, task_cost: torch.Tensor, tau: float | None, fallback: str = "wait"):
    """Index of the admissible candidate (c_safe < tau) with the lowest task cost.

    tau None: no safety evaluation (every candidate admissible; the ablations' 'no safety' rows).
    With no admissible candidate: fallback 'min_residual' -> the lowest-c_safe candidate, 'wait' -> None
    (the caller stands still). Returns (index or None, admissible mask (K,) bool)."""
    admissible = torch.ones_like(c_safe, dtype=torch.bool) if tau is None else c_safe < tau
    if bool(admissible.any()):
        masked = torch.where(admissible, task_cost, torch.full_like(task_cost, float("inf")))
        return int(torch.argmin(masked)), admissible
    if fallback == "min_residual":
        return int(torch.argmin(c_safe)), admissible
    if fallback != "wait":
        raise ValueError(f"fallback must be 'wait' or 'min_residual', got {fallback!r}")
    return None, admissible
