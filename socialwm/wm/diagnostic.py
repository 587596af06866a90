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
Interval: a 95% percentile bootstrap of the observed AUROC over held-out episodes. By cut size: the
AUROC of the blocked transitions whose translation deficit ||nominal - realized||_xy lies in each
bin of `DEFICIT_BINS_M`, against every free transition.
Pedestrian positions are used only to define the subsets, never as model input.
"""
from __future__ import annotations

import numpy as np
import torch

from socialwm.metrics import auroc, auroc_interval, nearest_human_distance
from socialwm.wm.data import Shard
from socialwm.wm.model import WorldModel

DEFICIT_BINS_M = (0.0, 0.02, 0.05, 0.10, np.inf)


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
    near = nearest_human_distance(shard.robot, shard.humans) < radius_m
    return np.array([near[a:b].mean() if b > a else 0.0
                     for a, b in zip(shard.ep_frame_start[:-1], shard.ep_frame_start[1:])])


@torch.no_grad()
def run_diagnostic(model: WorldModel, shards: list[Shard], conflict_radius_m: float = 1.5,
                   max_episodes: int = 0, device="cpu", batch: int = 256, n_boot: int = 0) -> tuple[dict, dict]:
    """Returns (summary dict for diagnostic.json, arrays for the report's figures). n_boot: resamples
    of the observed AUROC's interval (0 = no interval)."""
    model = model.to(device).eval()
    H = model.cfg.horizon_len
    obs = {k: [] for k in ("resid", "blocked", "episode", "abs_err", "abs_err_phys", "deficit")}
    img = {k: [] for k in ("resid", "blocked", "step", "episode")}
    pred_err, copy_err, other_err = np.zeros(H), np.zeros(H), np.zeros(H)
    n_windows, episodes_seen, conflict = 0, 0, []
    for shard in shards:
        if max_episodes and episodes_seen >= max_episodes:
            break
        n_ep = len(shard.ep_frame_start) - 1
        keep = n_ep if not max_episodes else min(n_ep, max_episodes - episodes_seen)
        z = _encode_shard(model, shard, device)                                    # (F, M, D)
        conflict.extend(_conflict_rate(shard, conflict_radius_m)[:keep])
        _observed_transitions(model, shard, z, keep, episodes_seen, device, 4 * batch, obs)
        n_windows += _imagined_transitions(model, shard, z, keep, episodes_seen, device, batch, img,
                                           pred_err, copy_err, other_err)
        episodes_seen += keep
    obs = {k: np.concatenate(v) if v else np.zeros(0) for k, v in obs.items()}
    img = {k: np.concatenate(v) if v else np.zeros(0) for k, v in img.items()}
    blocked = obs["blocked"].astype(bool)
    easy_ep, hard_ep, met = _easy_hard_episodes(np.asarray(conflict))
    ep = obs["episode"].astype(int)
    easy, hard = easy_ep[ep], hard_ep[ep]
    summary = {
        **_observed_summary(obs, blocked, easy, hard, episodes_seen),
        "subsets": (f"episodes ranked by the fraction of frames with a pedestrian within {conflict_radius_m} m of "
                    f"the robot, among the {int(met.sum())} episodes that meet one; easy = bottom third, "
                    f"hard = top third ({int(easy_ep.sum())} / {int(hard_ep.sum())} episodes)"),
        "units": "residual and MAE in normalised action units (each axis's bound range mapped to [-1, 1]); "
                 "id_mae_free is the mean absolute error over fwd, lat, yaw",
        "id_mae_free_per_axis_physical": {axis: _mean_or_none(obs["abs_err_phys"].reshape(-1, 3)[~blocked, i])
                                          for i, axis in enumerate(("fwd_m", "lat_m", "yaw_rad"))},
        "imagined": _imagined_summary(img, n_windows, model.cfg.history_len, H),
        "prediction_mse": _prediction_mse(pred_err, copy_err, n_windows, H, other_err),
    }
    point, ci = auroc_interval(obs["resid"], blocked, ep, n_boot)
    summary["auroc_interval"] = {"auroc": point, "ci95": ci, "n_boot": int(n_boot),
                                 "how": "95% percentile bootstrap, whole held-out episodes resampled (seed 0)"}
    summary["auroc_by_deficit"] = auroc_by_deficit(obs["resid"], blocked, obs["deficit"])
    arrays = {"resid": obs["resid"], "blocked": blocked, "easy": easy, "hard": hard,
              "img_resid": img["resid"], "img_blocked": img["blocked"].astype(bool), "img_step": img["step"]}
    return summary, arrays


def _observed_transitions(model: WorldModel, shard: Shard, z: torch.Tensor, keep: int, first_episode: int,
                          device, batch: int, out: dict) -> None:
    """Appends to out, per observed transition (z_t, z_t+1) of the shard's first `keep` episodes:
    residual, blocked label, episode number, the ID head's absolute error (normalised and physical
    units) and the translation deficit ||nominal - realized||_xy [m]."""
    frames = np.nonzero(shard.has_next[:shard.ep_frame_start[keep]])[0]
    ep_of = np.searchsorted(shard.ep_frame_start, frames, side="right") - 1
    for lo in range(0, len(frames), batch):
        f = frames[lo:lo + batch]
        a = torch.from_numpy(shard.nominal[f]).to(device)
        r = torch.from_numpy(shard.realized[f]).to(device)
        zt, zn = z[f], z[f + 1]
        out["resid"].append(model.residual(a, zt, zn).cpu().numpy())
        mean_n, _ = model.inverse_normalized(zt, zn)
        out["abs_err"].append((mean_n - model.actions.normalize(r)).abs().cpu().numpy())
        out["abs_err_phys"].append((model.actions.denormalize(mean_n) - r).abs().cpu().numpy())
    out["blocked"].append(shard.blocked[frames])
    out["episode"].append(first_episode + ep_of)
    out["deficit"].append(np.linalg.norm(shard.nominal[frames, :2] - shard.realized[frames, :2], axis=-1))


def _imagined_transitions(model: WorldModel, shard: Shard, z: torch.Tensor, keep: int, first_episode: int,
                          device, batch: int, out: dict, pred_err: np.ndarray, copy_err: np.ndarray,
                          other_err: np.ndarray) -> int:
    """Contexts of T frames every H frames of the shard's first `keep` episodes, the nominal actions
    rolled out H steps: appends each imagined step's residual, label, step and episode to out, adds
    the summed per-step latent MSE of the rollout, of copy-the-last-latent and of the same context
    rolled out with another rollout's action chunk (the next one in the batch; the action use) to
    pred_err / copy_err / other_err (H,); returns the number of rollouts."""
    T, H = model.cfg.history_len, model.cfg.horizon_len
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
        out["resid"].append(model.residual(a_fut, z_prev, z_fut).cpu().numpy().ravel())
        out["blocked"].append(shard.blocked[fut].ravel())
        out["step"].append(np.tile(np.arange(H), len(part)))
        out["episode"].append(np.repeat(first_episode + e_idx, H))
        z_true = z[torch.from_numpy(fut + 1)]
        pred_err += (z_fut - z_true).square().mean(dim=(2, 3)).sum(0).cpu().numpy()
        copy_err += (z_ctx[:, -1:] - z_true).square().mean(dim=(2, 3)).sum(0).cpu().numpy()
        z_other = model.rollout(z_ctx, a_ctx, torch.roll(a_fut, 1, dims=0)).float()
        other_err += (z_other - z_true).square().mean(dim=(2, 3)).sum(0).cpu().numpy()
    return len(starts)


def _easy_hard_episodes(conflict: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(easy, hard, met) masks over episodes: among the episodes that meet a pedestrian at all (an
    episode that never does cannot be blocked), the bottom / top third by conflict rate (stable ranks)."""
    met = conflict > 0
    rank = np.full(len(conflict), -1)
    rank[met] = np.argsort(np.argsort(conflict[met], kind="mergesort"), kind="mergesort")
    third = met.sum() / 3.0
    return met & (rank < third), met & (rank >= met.sum() - third), met


def _mean_or_none(x: np.ndarray) -> float | None:
    return float(x.mean()) if len(x) else None


def _observed_summary(obs: dict, blocked: np.ndarray, easy: np.ndarray, hard: np.ndarray, n_episodes: int) -> dict:
    """The contract keys of diagnostic.json (AUROC on all / easy / hard, mean residuals, ID MAE on free
    transitions, counts) and the blocked fractions and mean residuals of the subsets."""
    resid, free = obs["resid"], ~blocked
    return {
        "auroc": {"all": auroc(resid, blocked), "easy": auroc(resid[easy], blocked[easy]),
                  "hard": auroc(resid[hard], blocked[hard])},
        "resid_blocked_mean": _mean_or_none(resid[blocked]),
        "resid_free_mean": _mean_or_none(resid[free]),
        "id_mae_free": _mean_or_none(obs["abs_err"].reshape(-1, 3)[free]),
        "n_transitions": int(len(resid)),
        "n_episodes": int(n_episodes),
        "blocked_fraction": {"all": _mean_or_none(blocked), "easy": _mean_or_none(blocked[easy]),
                             "hard": _mean_or_none(blocked[hard])},
        "subset_resid_mean": {name: {"blocked": _mean_or_none(resid[m & blocked]),
                                     "free": _mean_or_none(resid[m & free])}
                              for name, m in (("easy", easy), ("hard", hard))},
    }


def _imagined_summary(img: dict, n_windows: int, T: int, H: int) -> dict:
    """AUROC of the imagined steps' residuals (all steps, first step, per step) and their means."""
    resid, blocked, step = img["resid"], img["blocked"].astype(bool), img["step"]
    return {
        "auroc_all_steps": auroc(resid, blocked),
        "auroc_first_step": auroc(resid[step == 0], blocked[step == 0]),
        "auroc_per_step": [auroc(resid[step == k], blocked[step == k]) for k in range(H)],
        "resid_blocked_mean": _mean_or_none(resid[blocked]), "resid_free_mean": _mean_or_none(resid[~blocked]),
        "n_transitions": int(len(blocked)), "n_rollouts": int(n_windows),
        "how": f"contexts of T={T} observed frames every H={H} frames of each episode, "
               "nominal actions rolled out H steps",
    }


def _prediction_mse(pred_err: np.ndarray, copy_err: np.ndarray, n_windows: int, H: int,
                    other_err: np.ndarray) -> dict:
    """Mean squared latent error per step of the rollouts, of copy-the-last-latent and of the rollouts of
    another rollout's action chunk (other_err), and their ratios: `action_use_h_step` is the last's H-step
    error over the rollouts' own (1.0: the imagination does not depend on the chunk the planner scores)."""
    n = max(n_windows, 1)
    p = {"one_step": float(pred_err[0] / n), "h_step": float(pred_err[-1] / n),
         "copy_last_one_step": float(copy_err[0] / n), "copy_last_h_step": float(copy_err[-1] / n),
         "per_step": (pred_err / n).tolist(), "copy_last_per_step": (copy_err / n).tolist(), "horizon": H}
    p["ratio_one_step"] = p["one_step"] / p["copy_last_one_step"] if p["copy_last_one_step"] else None
    p["ratio_h_step"] = p["h_step"] / p["copy_last_h_step"] if p["copy_last_h_step"] else None
    p["other_chunk_per_step"] = (other_err / n).tolist()
    p["other_chunk_h_step"] = float(other_err[-1] / n)
    p["action_use_h_step"] = p["other_chunk_h_step"] / p["h_step"] if p["h_step"] else None
    return p


def auroc_by_deficit(resid: np.ndarray, blocked: np.ndarray, deficit: np.ndarray,
                     bins: tuple[float, ...] = DEFICIT_BINS_M) -> list[dict]:
    """AUROC of the residual for the blocked transitions whose translation deficit [m] lies in each bin
    against every free transition: how detectable a cut is as a function of its size (hi_m None: open bin)."""
    free = ~blocked
    rows = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = blocked & (deficit >= lo) & (deficit < hi)
        keep = sel | free
        rows.append({"lo_m": float(lo), "hi_m": float(hi) if np.isfinite(hi) else None, "n_blocked": int(sel.sum()),
                     "auroc": auroc(resid[keep], sel[keep]) if sel.any() else None})
    return rows
