"""Calibrating the admissibility threshold tau on validation data (held-out episodes).

For every validation window (T context frames, then the H nominal actions that were actually
commanded) the world model imagines the chunk's future from the real context, exactly as the
planner does at run time, and c_safe is computed from the imagined transitions. A chunk is
"blocked" when the keep-out gate cut any of its H steps during collection. tau is then

- 'youden': the c_safe threshold maximising TPR - FPR (blocked chunks rejected minus free chunks
  rejected) over the validation chunks, or
- 'free_quantile': the given quantile of c_safe over fully free chunks, or
- 'blocked_recall': the highest threshold that still rejects the given share of blocked chunks
  (a safety-first operating point: Youden's J weighs a missed block and a needless rejection alike,
  where a missed block in closed loop is a collision and a needless rejection a slower chunk).

The result (tau, the chunk-level AUROC of c_safe, the rejection rates at tau) is what stages 06-08
write to eval/planner_calibration.json (computed once, cached by the world model and CALIBRATION_FIELDS).
"""
from __future__ import annotations

import numpy as np
import torch

from socialwm.planner.config import TAU_RULES
from socialwm.planner.select import safety_cost
from socialwm.wm.data import Windows


@torch.inference_mode()
def chunk_safety_costs(wm, val_shards, max_chunks: int = 0, batch_size: int = 256, seed: int = 0,
                       device="cpu", metric: str = "xy") -> tuple[np.ndarray, np.ndarray]:
    """(c_safe (n,), blocked (n,) bool) of validation chunks imagined from their real context."""
    t, h = wm.cfg.history_len, wm.cfg.horizon_len
    windows = Windows(val_shards, t + h)
    if len(windows) == 0:
        raise ValueError(f"no validation window of {t + h} frames; collect longer episodes or lower T / H")
    rows = np.arange(len(windows))
    if max_chunks and len(rows) > max_chunks:
        rows = np.sort(np.random.default_rng(seed).choice(rows, max_chunks, replace=False))
    costs, labels = [], []
    for lo in range(0, len(rows), batch_size):
        b = windows.batch(rows[lo:lo + batch_size], device)
        z = wm.encode(b["tokens"][:, :t])                                   # (B, T, M, D)
        a_ctx, chunk = b["nominal"][:, :t - 1], b["nominal"][:, t - 1:t - 1 + h]
        z_future = wm.rollout(z, a_ctx, chunk)
        costs.append(safety_cost(wm, z[:, -1], chunk, z_future, metric).float().cpu().numpy())
        labels.append(b["blocked"][:, t - 1:t - 1 + h].any(dim=1).cpu().numpy())
    return np.concatenate(costs), np.concatenate(labels)


def youden_threshold(scores: np.ndarray, labels: np.ndarray) -> float:
    """The threshold t maximising TPR - FPR of "score >= t is blocked" over the distinct scores (the
    highest such t on ties; inf when no threshold beats TPR - FPR = 0)."""
    scores, labels = np.asarray(scores), np.asarray(labels, bool)
    order = np.argsort(-scores, kind="mergesort")
    s, y = scores[order], labels[order]
    last = np.r_[np.flatnonzero(np.diff(s)), len(s) - 1]                   # last index of each distinct score
    tpr, fpr = np.cumsum(y)[last] / y.sum(), np.cumsum(~y)[last] / (~y).sum()
    return float(np.r_[np.inf, s[last]][np.argmax(np.r_[0.0, tpr - fpr])])


def pick_tau(c_safe: np.ndarray, blocked: np.ndarray, rule: str = "youden", free_quantile: float = 0.9,
             blocked_recall: float = 0.9) -> dict:
    """tau and its operating point from chunk costs and labels (module docstring)."""
    from socialwm.metrics import auroc as auroc_of

    free = ~blocked
    if free.sum() == 0:
        raise ValueError("no free validation chunk to calibrate tau on")
    auroc = auroc_of(c_safe, blocked)
    if rule == "free_quantile" or auroc is None:
        tau = float(np.quantile(c_safe[free], free_quantile))
    elif rule == "youden":
        tau = youden_threshold(c_safe, blocked)                # admissible is c_safe < tau
        tau = tau if np.isfinite(tau) else float(c_safe.max())
    elif rule == "blocked_recall":
        scores = np.sort(c_safe[blocked])                      # rejected: c_safe >= tau
        need = int(np.ceil(blocked_recall * len(scores) - 1e-9))
        tau = float(scores[len(scores) - max(need, 1)])
    else:
        raise ValueError(f"tau_rule must be one of {TAU_RULES}, got {rule!r}")
    rejected = c_safe >= tau
    return {"tau": tau, "rule": rule, "chunks": int(len(c_safe)), "blocked_chunks": int(blocked.sum()),
            "auroc_chunks": auroc,
            "reject_blocked": float(rejected[blocked].mean()) if blocked.any() else None,
            "reject_free": float(rejected[free].mean()),
            "c_safe_free_median": float(np.median(c_safe[free])),
            "c_safe_blocked_median": float(np.median(c_safe[blocked])) if blocked.any() else None}

# the planner fields calibrate_tau reads: the key of the cached calibration (eval/experiment.py)
CALIBRATION_FIELDS = ("tau", "tau_rule", "tau_free_quantile", "tau_blocked_recall", "calibration_chunks",
                      "safety_metric")


def calibrate_tau(wm, val_shards, planner_cfg, device="cpu") -> dict:
    """tau from planner_cfg.tau when given, else calibrated on val_shards by planner_cfg.tau_rule."""
    c_safe, blocked = chunk_safety_costs(wm, val_shards, planner_cfg.calibration_chunks, device=device,
                                         metric=planner_cfg.safety_metric)
    result = pick_tau(c_safe, blocked, planner_cfg.tau_rule, planner_cfg.tau_free_quantile,
                      planner_cfg.tau_blocked_recall)
    if planner_cfg.tau is not None:
        result.update(calibrated_tau=result["tau"], tau=float(planner_cfg.tau), rule="fixed in params")
        rejected = c_safe >= planner_cfg.tau
        result.update(reject_blocked=float(rejected[blocked].mean()) if blocked.any() else None,
                      reject_free=float(rejected[~blocked].mean()))
    return result
