"""What the planner's latents hold of the pedestrians around the robot: a probe (stage 03's diagnostic; no
planner reads it).

The probe reads the world model's latents of the last `history` frames and the actions issued between them,
and regresses, for each of SECTORS bearing sectors of 30 degrees around the robot (sector j centred
30 j degrees left of the heading), the distance to the nearest pedestrian centre in it, clipped at MAX_M.
The simulator's pedestrian positions are its labels, so it is a measurement, never an input of a method.
It is fit on the train split's frames and scored on the val split's (other episodes) per sector group:
`in_view` (sector centres within the camera's half field of view), `beside` (up to 105 degrees) and
`behind` (the rest), by the AUROC of "a pedestrian within NEAR_M" against minus the predicted distance (per
sector, then averaged over the group's sectors, so that the sectors' different base rates do not count as
a detection), the mean absolute error where one is within 1.5 m, and how often one is within NEAR_M. The camera sees
`hfov_deg` ahead, so what the probe finds beside and behind the robot can only come from the history.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from socialwm.metrics import auroc

SECTORS = 12
SECTOR_DEG = 360.0 / SECTORS
MAX_M = 2.5
NEAR_M = 1.0
MAE_BELOW_M = 1.5
BESIDE_DEG = 105.0


def sector_distances(robot: np.ndarray, humans: np.ndarray) -> np.ndarray:
    """(F, SECTORS) float32: per frame and bearing sector (robot frame, sector j centred at j x SECTOR_DEG,
    counter-clockwise), the distance to the nearest pedestrian centre in it, MAX_M where none is nearer.
    robot (F, 3) x, y, yaw; humans (F, N, 2) NaN-padded."""
    out = np.full((len(robot), SECTORS), MAX_M, np.float32)
    if humans is None or humans.size == 0:
        return out
    rel = humans - robot[:, None, :2]
    c, s = np.cos(robot[:, 2])[:, None], np.sin(robot[:, 2])[:, None]
    fx, fy = rel[..., 0] * c + rel[..., 1] * s, -rel[..., 0] * s + rel[..., 1] * c
    dist = np.hypot(fx, fy)
    ok = np.isfinite(dist)
    bearing = np.degrees(np.arctan2(np.where(ok, fy, 0.0), np.where(ok, fx, 1.0)))
    sector = (np.floor((bearing + SECTOR_DEG / 2) % 360.0 / SECTOR_DEG).astype(np.int64)) % SECTORS
    rows, cols = np.nonzero(ok)
    np.minimum.at(out, (rows, sector[rows, cols]), np.minimum(dist[rows, cols], MAX_M).astype(np.float32))
    return out


def sector_centre_deg(j: int) -> float:
    """Sector j's centre bearing in (-180, 180] degrees (+ = left)."""
    c = j * SECTOR_DEG
    return c - 360.0 if c > 180.0 else c


def sector_groups(hfov_deg: float) -> dict[str, list[int]]:
    """The sector ids of each group by their centre's absolute bearing: in view (<= hfov_deg / 2), beside
    (<= BESIDE_DEG), behind."""
    groups = {"in_view": [], "beside": [], "behind": []}
    for j in range(SECTORS):
        b = abs(sector_centre_deg(j))
        groups["in_view" if b <= hfov_deg / 2 else "beside" if b <= BESIDE_DEG else "behind"].append(j)
    return groups


def frame_history(ep_frame_start: np.ndarray, history: int) -> np.ndarray:
    """(F, history) int64: for each frame the indices of the last `history` frames of its episode, oldest
    first, repeating the episode's first frame before it started. ep_frame_start (E+1,)."""
    n = int(ep_frame_start[-1])
    first = np.repeat(ep_frame_start[:-1], np.diff(ep_frame_start))
    idx = np.arange(n)
    return np.stack([np.maximum(idx - k, first) for k in range(history - 1, -1, -1)], axis=1)


class PedestrianProbe(nn.Module):
    """(B, T, M, D) latents and (B, T, 3) normalised actions (the last frame's zeroed: not issued yet) ->
    (B, SECTORS) distances: a per-token projection, then an MLP over every frame's tokens and actions."""

    def __init__(self, tokens: int, dim: int, history: int, token_dim: int = 32, hidden: int = 512):
        super().__init__()
        self.token = nn.Sequential(nn.Linear(dim, token_dim), nn.GELU())
        self.net = nn.Sequential(nn.Linear(history * (tokens * token_dim + 3), hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden // 2), nn.GELU(), nn.Linear(hidden // 2, SECTORS))

    def forward(self, z: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([self.token(z).flatten(2), a], dim=-1).flatten(1))


def _inputs(z: torch.Tensor, a: torch.Tensor, hist: torch.Tensor, rows: torch.Tensor):
    h = hist[rows]
    actions = a[h].clone()
    actions[:, -1] = 0.0
    return z[h], actions


def fit_probe(train: dict, val: dict, hfov_deg: float, epochs: int, seed: int = 0, batch: int = 256,
              lr: float = 1e-3) -> dict:
    """Fit a PedestrianProbe on `train` and score it on `val`; each a dict of z (F, M, D) float tensor,
    a (F, 3) normalised actions issued at each frame, hist (F, T) `frame_history` rows, y (F, SECTORS)
    `sector_distances`. Returns the diagnostic's summary (module docstring)."""
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    f, (m, d) = len(train["y"]), train["z"].shape[1:]
    probe = PedestrianProbe(m, d, train["hist"].shape[1])
    opt = torch.optim.AdamW(probe.parameters(), lr=lr, weight_decay=1e-4)
    y_train = torch.as_tensor(train["y"])
    for _ in range(epochs):
        perm = torch.randperm(f, generator=gen)
        for lo in range(0, f, batch):
            rows = perm[lo:lo + batch]
            loss = (probe(*_inputs(train["z"], train["a"], train["hist"], rows)) - y_train[rows]).square().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
    probe.eval()
    n_val = len(val["y"])
    with torch.no_grad():
        pred = torch.cat([probe(*_inputs(val["z"], val["a"], val["hist"], torch.arange(lo, min(lo + 1024, n_val))))
                          for lo in range(0, n_val, 1024)]).numpy()
    y = np.asarray(val["y"])
    groups = {}
    for name, cols in sector_groups(hfov_deg).items():
        yt, yp = y[:, cols].ravel(), pred[:, cols].ravel()
        near, close = yt < NEAR_M, yt < MAE_BELOW_M
        per_sector = [auroc(-pred[:, j], y[:, j] < NEAR_M) for j in cols]     # None where a class is empty
        scored = [v for v in per_sector if v is not None]
        groups[name] = {"sectors_deg": [round(sector_centre_deg(j), 1) for j in cols],
                        "near_rate": float(near.mean()) if len(yt) else None,
                        "auroc_near": float(np.mean(scored)) if scored else None,
                        "auroc_near_per_sector": per_sector,
                        "mae_near_m": float(np.abs(yt[close] - yp[close]).mean()) if close.any() else None}
    return {"sectors": SECTORS, "max_m": MAX_M, "near_m": NEAR_M, "history": int(train["hist"].shape[1]),
            "epochs": int(epochs), "train_frames": int(f), "val_frames": int(len(y)), "groups": groups}


@torch.no_grad()
def _split_arrays(model, shards, max_frames: int, rng: np.random.Generator, device) -> dict:
    from socialwm.wm.diagnostic import _encode_shard

    z, a, hist, y, offset = [], [], [], [], 0
    for shard in shards:
        z.append(_encode_shard(model, shard, device).cpu())
        a.append(model.actions.normalize(torch.as_tensor(shard.nominal, dtype=torch.float32).to(device)).cpu())
        hist.append(torch.as_tensor(frame_history(shard.ep_frame_start, model.cfg.history_len) + offset))
        y.append(sector_distances(shard.robot.astype(np.float64), shard.humans))
        offset += len(shard.nominal)
    out = {"z": torch.cat(z), "a": torch.cat(a), "hist": torch.cat(hist), "y": np.concatenate(y)}
    if max_frames and len(out["y"]) > max_frames:                        # a subset of the frames, whole history kept
        keep = torch.as_tensor(np.sort(rng.choice(len(out["y"]), max_frames, replace=False)))
        out["hist"], out["y"] = out["hist"][keep], out["y"][keep.numpy()]
    return out


def pedestrian_diagnostic(model, train_shards, val_shards, hfov_deg: float, epochs: int, max_frames: int = 0,
                          seed: int = 0, device="cpu") -> dict:
    """`fit_probe` on a world model's latents of the train shards (at most max_frames frames; 0 = all) and
    scored on the val shards (both loaded with their pedestrians)."""
    model = model.to(device).eval()
    rng = np.random.default_rng(seed)
    train = _split_arrays(model, train_shards, max_frames, rng, device)
    val = _split_arrays(model, val_shards, 0, rng, device)
    if not math.isfinite(float(train["z"].abs().max())):
        raise ValueError("pedestrian probe: the world model's latents are not finite")
    return fit_probe(train, val, hfov_deg, epochs, seed)
