"""The residual diagnostic (paper Table "residual", section 4.6) on held-out episodes.

Observed transitions: every (z_t, z_{t+1}) of the held-out episodes; the residual is
||a_t - I(z_t, z_{t+1} - z_t)||_xy in normalised action units (`WorldModel.residual`), scored
against the gate's blocked / free label by AUROC, on all transitions and on an Easy and a Hard
subset of episodes (fewest and most pedestrian conflicts: the episodes that meet a pedestrian,
ranked by the fraction of their frames with one within `diag_conflict_radius_m` of the robot,
bottom and top third).
Imagined transitions: from every T-frame context (episode-aligned, stride H), the world model
rolls the nominal actions out H steps; the residual of each imagined step, (z_hat_k, z_hat_{k+1}),
is scored against the label of the real transition it stands for. This is what the planner sees.
Prediction error: mean squared latent error one step and H steps ahead, beside copy-the-last-latent.
Pedestrian positions are used only to define the subsets, never as model input.
"""
from __future__ import annotations

import numpy as np
import torch

from socialwm.wm.data import Shard
from socialwm.wm.model import WorldModel


def auroc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve (Mann-Whitney U with average ranks for ties); None if one class is empty."""
    scores, labels = np.asarray(scores, np.float64), np.asarray(labels, bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    # average ranks over ties
    _, first, counts = np.unique(sorted_scores, return_index=True, return_counts=True)
    avg = first + (counts - 1) / 2.0 + 1.0
    ranks[order] = np.repeat(avg, counts)
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def roc_curve(scores: np.ndarray, labels: np.ndarray, points: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """(fpr, tpr) at up to `points` thresholds, for plotting."""
    scores, labels = np.asarray(scores, np.float64), np.asarray(labels, bool)
    order = np.argsort(-scores, kind="mergesort")
    tp = np.cumsum(labels[order]) / max(labels.sum(), 1)
    fp = np.cumsum(~labels[order]) / max((~labels).sum(), 1)
    idx = np.unique(np.linspace(0, len(scores) - 1, min(points, len(scores))).astype(int))
    return np.concatenate([[0.0], fp[idx]]), np.concatenate([[0.0], tp[idx]])


@torch.no_grad()
def _encode_shard(model: WorldModel, shard: Shard, device, batch: int = 512) -> torch.Tensor:
    out = []
    for lo in range(0, len(shard.tokens), batch):
        tok = torch.from_numpy(np.asarray(shard.tokens[lo:lo + batch], np.float32)).to(device)
        out.append(model.encode(tok).float())
    return torch.cat(out)  # (F, M, D)


def _conflict_rate(shard: Shard, radius_m: float) -> np.ndarray:
    """Per episode: fraction of frames with a pedestrian within radius_m of the robot."""
    if shard.humans is None or shard.humans.shape[1] == 0:
        return np.zeros(len(shard.ep_frame_start) - 1)
    d = np.linalg.norm(shard.humans - shard.robot[:, None, :2], axis=-1)
    near = np.nan_to_num(d, nan=np.inf).min(axis=1) < radius_m
    return np.array([near[a:b].mean() if b > a else 0.0
                     for a, b in zip(shard.ep_frame_start[:-1], shard.ep_frame_start[1:])])


@torch.no_grad()
def run_diagnostic(model: WorldModel, shards: list[Shard], conflict_radius_m: float = 1.5,
                   max_episodes: int = 0, device="cpu", batch: int = 256) -> tuple[dict, dict]:
    """Returns (summary dict for diagnostic.json, arrays for the report's figures)."""
    model = model.to(device).eval()
    T, H = model.cfg.history_len, model.cfg.horizon_len
    obs = {k: [] for k in ("resid", "blocked", "episode", "abs_err", "abs_err_phys")}
    img = {k: [] for k in ("resid", "blocked", "step", "episode")}
    pred_err = np.zeros(H)
    copy_err = np.zeros(H)
    n_windows, episodes_seen, conflict = 0, 0, []
    for shard in shards:
        n_ep = len(shard.ep_frame_start) - 1
        if max_episodes and episodes_seen >= max_episodes:
            break
        keep = n_ep if not max_episodes else min(n_ep, max_episodes - episodes_seen)
        z = _encode_shard(model, shard, device)                                    # (F, M, D)
        rate = _conflict_rate(shard, conflict_radius_m)
        for e in range(keep):
            conflict.append(rate[e])
        # ---- observed transitions ----
        frames = np.nonzero(shard.has_next[:shard.ep_frame_start[keep]])[0]
        ep_of = np.searchsorted(shard.ep_frame_start, frames, side="right") - 1
        for lo in range(0, len(frames), 4 * batch):
            f = frames[lo:lo + 4 * batch]
            a = torch.from_numpy(shard.nominal[f]).to(device)
            r = torch.from_numpy(shard.realized[f]).to(device)
            zt, zn = z[f], z[f + 1]
            obs["resid"].append(model.residual(a, zt, zn).cpu().numpy())
            mean_n, _ = model.inverse_normalized(zt, zn)
            obs["abs_err"].append((mean_n - model.actions.normalize(r)).abs().cpu().numpy())
            obs["abs_err_phys"].append((model.actions.denormalize(mean_n) - r).abs().cpu().numpy())
        obs["blocked"].append(shard.blocked[frames])
        obs["episode"].append(episodes_seen + ep_of)
        # ---- imagined transitions: contexts of T frames, H nominal actions rolled out ----
        starts = []
        for e in range(keep):
            a0, b0 = int(shard.ep_frame_start[e]), int(shard.ep_frame_start[e + 1])
            for s in range(a0, b0 - T - H + 1, H):
                if shard.has_next[s:s + T + H - 1].all():
                    starts.append((e, s))
        for lo in range(0, len(starts), batch):
            part = np.array(starts[lo:lo + batch])
            e_idx, s_idx = part[:, 0], part[:, 1]
            ctx = s_idx[:, None] + np.arange(T)                                    # (B, T)
            fut = s_idx[:, None] + T - 1 + np.arange(H)                            # frames issuing a_future
            z_ctx = z[torch.from_numpy(ctx)]
            a_ctx = torch.from_numpy(shard.nominal[ctx[:, :-1]]).to(device)
            a_fut = torch.from_numpy(shard.nominal[fut]).to(device)
            z_fut = model.rollout(z_ctx, a_ctx, a_fut).float()                     # (B, H, M, D)
            z_prev = torch.cat([z_ctx[:, -1:], z_fut[:, :-1]], dim=1)
            img["resid"].append(model.residual(a_fut, z_prev, z_fut).cpu().numpy().ravel())
            img["blocked"].append(shard.blocked[fut].ravel())
            img["step"].append(np.tile(np.arange(H), len(part)))
            img["episode"].append(np.repeat(episodes_seen + e_idx, H))
            z_true = z[torch.from_numpy(fut + 1)]
            pred_err += (z_fut - z_true).square().mean(dim=(2, 3)).sum(0).cpu().numpy()
            copy_err += (z_ctx[:, -1:] - z_true).square().mean(dim=(2, 3)).sum(0).cpu().numpy()
            n_windows += len(part)
        episodes_seen += keep
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in obs.items()}
    icat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in img.items()}
    resid, blocked, ep = cat["resid"], cat["blocked"].astype(bool), cat["episode"].astype(int)

    # Easy / Hard: among the episodes that meet a pedestrian at all (an episode that never does
    # cannot be blocked), the bottom / top third by pedestrian-conflict rate (stable ranks)
    conflict = np.asarray(conflict)
    met = conflict > 0
    rank = np.full(len(conflict), -1)
    rank[met] = np.argsort(np.argsort(conflict[met], kind="mergesort"), kind="mergesort")
    third = met.sum() / 3.0
    easy_ep, hard_ep = met & (rank < third), met & (rank >= met.sum() - third)
    easy, hard = easy_ep[ep], hard_ep[ep]
    free = ~blocked
    abs_err, abs_phys = cat["abs_err"].reshape(-1, 3), cat["abs_err_phys"].reshape(-1, 3)
    mean_or_none = lambda x: float(x.mean()) if len(x) else None
    ib = icat["blocked"].astype(bool)
    summary = {
        "auroc": {"all": auroc(resid, blocked), "easy": auroc(resid[easy], blocked[easy]),
                  "hard": auroc(resid[hard], blocked[hard])},
        "resid_blocked_mean": mean_or_none(resid[blocked]),
        "resid_free_mean": mean_or_none(resid[free]),
        "id_mae_free": mean_or_none(abs_err[free]),
        "n_transitions": int(len(resid)),
        "n_episodes": int(episodes_seen),
        # ---- extras ----
        "blocked_fraction": {"all": mean_or_none(blocked), "easy": mean_or_none(blocked[easy]),
                             "hard": mean_or_none(blocked[hard])},
        "subset_resid_mean": {name: {"blocked": mean_or_none(resid[m & blocked]), "free": mean_or_none(resid[m & free])}
                              for name, m in (("easy", easy), ("hard", hard))},
        "subsets": (f"episodes ranked by the fraction of frames with a pedestrian within {conflict_radius_m} m of "
                    f"the robot, among the {int(met.sum())} episodes that meet one; easy = bottom third, hard = top third "
                    f"({int(easy_ep.sum())} / {int(hard_ep.sum())} episodes)"),
        "units": "residual and MAE in normalised action units (each axis's bound range mapped to [-1, 1]); "
                 "id_mae_free is the mean absolute error over fwd, lat, yaw",
        "id_mae_free_per_axis_physical": {"fwd_m": mean_or_none(abs_phys[free, 0]), "lat_m": mean_or_none(abs_phys[free, 1]),
                                          "yaw_rad": mean_or_none(abs_phys[free, 2])},
        "imagined": {
            "auroc_all_steps": auroc(icat["resid"], ib),
            "auroc_first_step": auroc(icat["resid"][icat["step"] == 0], ib[icat["step"] == 0]),
            "auroc_per_step": [auroc(icat["resid"][icat["step"] == k], ib[icat["step"] == k]) for k in range(H)],
            "resid_blocked_mean": mean_or_none(icat["resid"][ib]), "resid_free_mean": mean_or_none(icat["resid"][~ib]),
            "n_transitions": int(len(ib)), "n_rollouts": int(n_windows),
            "how": f"contexts of T={T} observed frames every H={H} frames of each episode, nominal actions rolled out H steps",
        },
        "prediction_mse": {
            "one_step": float(pred_err[0] / max(n_windows, 1)), "h_step": float(pred_err[-1] / max(n_windows, 1)),
            "copy_last_one_step": float(copy_err[0] / max(n_windows, 1)),
            "copy_last_h_step": float(copy_err[-1] / max(n_windows, 1)),
            "per_step": (pred_err / max(n_windows, 1)).tolist(),
            "copy_last_per_step": (copy_err / max(n_windows, 1)).tolist(), "horizon": H,
        },
    }
    p = summary["prediction_mse"]
    p["ratio_one_step"] = p["one_step"] / p["copy_last_one_step"] if p["copy_last_one_step"] else None
    p["ratio_h_step"] = p["h_step"] / p["copy_last_h_step"] if p["copy_last_h_step"] else None
    arrays = {"resid": resid, "blocked": blocked, "easy": easy, "hard": hard,
              "img_resid": icat["resid"], "img_blocked": ib, "img_step": icat["step"]}
    return summary, arrays
