"""Goal-cost landscape: how an image cost ranks real views around a goal image's pose (docs/metrics.md).

For a node of the topological memory (or the final goal) the camera view is rendered, as node
images are (`socialwm.eval.topomap`: no pedestrians, the scene's floor style), at poses on a grid
around the node: positions within `radius_m` on a `step_m` grid that lie on the robot's navigable
area, each at the node's yaw plus a few offsets; the node's own pose is left out (the robot never
sees the goal image's exact view). The views are encoded in batches by any encode function (the
frozen encoder's tokens, or the planner's latents) and every cost in `COSTS` scores them against the
node image's latent. `summarize` says where the cost's minimum lies and how well the cost orders the
views by their distance from the node.

Pure functions of a scene, a camera config and an encode function; no world model. torch is imported
where it is used, so the params loader can check cost names against `COSTS` without it.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:
    import torch

BANDS_M: tuple[tuple[float, float], ...] = ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0))


def _view_cost(kind: str) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The planner's image cost of `kind` (`socialwm.planner.select.image_cost`) on one latent per view,
    as a chunk of one step: z (P, M, D), z_goal (M, D) -> (P,)."""
    def cost(z: torch.Tensor, z_goal: torch.Tensor) -> torch.Tensor:
        from socialwm.planner.select import image_cost

        return image_cost(z[:, None], z_goal, kind)
    return cost


# name -> (latents (P, M, D), goal latent (M, D)) -> (P,) cost, lower = closer to the goal: eq. 10's cosine of the
# token-flattened latents, the mean per-token cosine, the mean squared difference (DINO-WM / LeWM)
COSTS: dict[str, Callable[[torch.Tensor, torch.Tensor], torch.Tensor]] = {
    "cosine_flat": _view_cost("cosine_max"),
    "cosine_token": _view_cost("cosine_token_max"),
    "mse": _view_cost("mse_last"),
}


def grid_poses(node_pose, radius_m: float, step_m: float, yaw_offsets_deg: Sequence[float],
               free: Callable[[np.ndarray], np.ndarray] | None = None, include_node: bool = False) -> np.ndarray:
    """(P, 3) poses x, y [m], yaw [rad] around node_pose (3,): grid offsets (i, j) * step_m with
    |offset| <= radius_m, each position at node yaw + each offset; free: (n, 2) -> (n,) bool keeps the
    positions on the navigable area (e.g. `NavGrid.is_free(.., component=True)`); the node's own pose
    (offset 0, yaw offset 0) only with include_node."""
    if not (radius_m > 0 and step_m > 0):
        raise ValueError(f"radius_m and step_m must be > 0, got {radius_m!r}, {step_m!r}")
    n = int(math.floor(radius_m / step_m + 1e-9))
    ij = np.array([(i, j) for i in range(-n, n + 1) for j in range(-n, n + 1)], np.float64) * step_m
    ij = ij[np.hypot(ij[:, 0], ij[:, 1]) <= radius_m + 1e-9]
    xy = np.asarray(node_pose, np.float64)[:2] + ij
    if free is not None:
        keep = np.asarray(free(xy), bool)
        keep[np.all(np.abs(ij) < 1e-12, axis=1)] = True            # the node itself stays
        xy = xy[keep]
    yaw0 = float(node_pose[2])
    poses = [(x, y, yaw0 + math.radians(o)) for x, y in xy for o in yaw_offsets_deg]
    out = np.array(poses, np.float64).reshape(-1, 3)
    if not include_node:
        at_node = (np.hypot(out[:, 0] - node_pose[0], out[:, 1] - node_pose[1]) < 1e-9) & \
                  (np.abs(np.angle(np.exp(1j * (out[:, 2] - yaw0)))) < 1e-9)
        out = out[~at_node]
    return out


def render_views(poses: np.ndarray, scene, cam_cfg, family: str | None = None) -> np.ndarray:
    """(P, H, W, 3) uint8 views at poses (P, 3), rendered as the memory's node images are (no pedestrians)."""
    from socialwm.eval import topomap

    return topomap.render_views(np.asarray(poses, np.float64), scene, cam_cfg, family)


def encode(images: np.ndarray, encode_fn: Callable[[np.ndarray], torch.Tensor], batch_size: int = 64) -> torch.Tensor:
    """(P, M, D) float32 latents of images (P, H, W, 3) uint8, encode_fn applied in batches of batch_size."""
    import torch

    out = [encode_fn(images[i:i + batch_size]).float().cpu() for i in range(0, len(images), max(1, batch_size))]
    return torch.cat(out) if out else torch.zeros(0)


def costs(z: torch.Tensor, z_goal: torch.Tensor, names: Sequence[str] = tuple(COSTS)) -> dict[str, np.ndarray]:
    """{cost name: (P,) float64} of latents z (P, M, D) against the goal latent (M, D), lower = closer."""
    unknown = [n for n in names if n not in COSTS]
    if unknown:
        raise ValueError(f"unknown cost(s) {unknown}; choose from {sorted(COSTS)}")
    import torch

    with torch.no_grad():
        return {n: COSTS[n](z.float(), z_goal.float()).double().cpu().numpy() for n in names}


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman rank correlation (average ranks for ties); None with fewer than 3 points or a constant input."""
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    from scipy.stats import spearmanr

    rho = float(spearmanr(x, y).statistic)
    return rho if math.isfinite(rho) else None


def summarize(cost: np.ndarray, poses: np.ndarray, node_pose, near_m: float = 0.2,
              bands_m: Sequence[tuple[float, float]] = BANDS_M) -> dict:
    """One node's landscape under one cost: err_at_min_m (distance [m] of the argmin view's position from
    the node), yaw_err_deg (|yaw difference| of that view), argmin_near (err_at_min_m <= near_m),
    spearman {"lo-hi": rho or None}: rank correlation of cost and distance over the views whose distance
    lies in [lo, hi) (positive: the cost grows away from the node), views: P."""
    cost, poses = np.asarray(cost, np.float64), np.asarray(poses, np.float64)
    dist = np.hypot(poses[:, 0] - node_pose[0], poses[:, 1] - node_pose[1])
    k = int(np.argmin(cost))
    yaw_err = abs(math.degrees(math.atan2(math.sin(poses[k, 2] - node_pose[2]), math.cos(poses[k, 2] - node_pose[2]))))
    rho = {}
    for lo, hi in bands_m:
        sel = (dist >= lo - 1e-9) & (dist < hi - 1e-9)
        rho[f"{lo:g}-{hi:g}"] = spearman(cost[sel], dist[sel])
    return {"err_at_min_m": float(dist[k]), "yaw_err_deg": float(yaw_err),
            "argmin_near": bool(dist[k] <= near_m + 1e-9), "spearman": rho, "views": int(len(cost))}


def aggregate(nodes: list[dict], n_boot: int = 1000, seed: int = 0) -> dict:
    """Over nodes' `summarize` dicts (one cost): err_at_min_m (mean), argmin_near (share), each with its
    95% bootstrap interval over nodes; yaw_err_deg (mean); spearman {band: mean over nodes with a value}."""
    from socialwm.metrics import bootstrap_ci

    if not nodes:
        return {"nodes": 0}
    err = [n["err_at_min_m"] for n in nodes]
    near = [float(n["argmin_near"]) for n in nodes]
    rho = {}
    for band in nodes[0]["spearman"]:
        vals = [n["spearman"][band] for n in nodes if n["spearman"][band] is not None]
        rho[band] = float(np.mean(vals)) if vals else None
    return {"nodes": len(nodes), "err_at_min_m": float(np.mean(err)),
            "err_at_min_ci95": list(bootstrap_ci(err, n_boot, seed)),
            "argmin_near": float(np.mean(near)), "argmin_near_ci95": list(bootstrap_ci(near, n_boot, seed)),
            "yaw_err_deg": float(np.mean([n["yaw_err_deg"] for n in nodes])), "spearman": rho}


def node_landscape(node_pose, goal_latent: torch.Tensor, scene, cam_cfg, encode_fn, radius_m: float = 2.0,
                   step_m: float = 0.2, yaw_offsets_deg: Sequence[float] = (-45.0, 0.0, 45.0),
                   cost_names: Sequence[str] = tuple(COSTS), free=None, batch_size: int = 64,
                   near_m: float = 0.2) -> dict:
    """One node: the grid views (`grid_poses`, `render_views`), encoded by encode_fn ((B, H, W, 3) uint8 ->
    (B, M, D)), scored by each cost against goal_latent (M, D); {cost name: `summarize` dict}."""
    poses = grid_poses(node_pose, radius_m, step_m, yaw_offsets_deg, free)
    z = encode(render_views(poses, scene, cam_cfg, scene.family), encode_fn, batch_size)
    return {name: summarize(c, poses, node_pose, near_m) for name, c in costs(z, goal_latent, cost_names).items()}
