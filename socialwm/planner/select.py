"""Evaluate and select (paper eq. 7-10): the safety cost, the task costs and the admissible choice.

All functions take the K candidates of one planning step in one batch.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from socialwm.kinematics import integrate_chunk
from socialwm.planner.config import IMAGE_COSTS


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


def image_cost(z_future: torch.Tensor, z_goal: torch.Tensor, kind: str = "cosine_max") -> torch.Tensor:
    """(K,): the image goals' cost of K chunks' imagined latents (K, H, M, D) against the goal latent (M, D).

    kind (`IMAGE_COSTS`): 'cosine_max', the paper's eq. 10: minus the max over the chunk's steps of the
    cosine similarity, both latents flattened over tokens; 'cosine_last': the same at the chunk's last
    step only; 'cosine_token_max': minus the max over steps of the mean per-token cosine; 'mse_last':
    the mean squared difference at the last step (DINO-WM's and LeWM's goal cost)."""
    if kind not in IMAGE_COSTS:
        raise ValueError(f"image cost must be one of {', '.join(IMAGE_COSTS)}, got {kind!r}")
    k, h = z_future.shape[:2]
    if kind == "mse_last":
        return (z_future[:, -1] - z_goal[None]).pow(2).flatten(1).mean(dim=1)
    if kind == "cosine_token_max":
        sim = F.cosine_similarity(z_future, z_goal[None, None].expand_as(z_future), dim=-1).mean(dim=-1)
    else:
        sim = F.cosine_similarity(z_future.reshape(k, h, -1), z_goal.reshape(1, 1, -1), dim=-1)
    return -(sim[:, -1] if kind == "cosine_last" else sim.max(dim=1).values)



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
