"""Pose decodability and latent goal ranking (paper table "latent representation ablation").

Both tests are drawn once (`make_probe_set`) and then scored for every representation, so every
row sees the same frame pairs and the same goals. A representation is a `features_fn`: global
frame ids (n,) -> latents (n, ...) float, flattened here to (n, F).

Pose decodability: pairs (i, i+g) of frames of one episode, g in pair_gaps. Target: the motion
from frame i to frame i+g in frame i's body frame, (dx [m] forward, dy [m] left, dyaw [rad]
wrapped to (-pi, pi]). Probe: ridge regression on standardised pair features ('concat' =
[z_i, z_j] by default), fitted on train-split pairs, alpha per component by k-fold
cross-validation whose folds hold out whole train scenes (as the val split's scenes are unseen);
R^2 per component on val-split pairs (val scenes are disjoint from train's), with a 95%
percentile-bootstrap interval over val pairs.

Goal ranking: for each goal frame (val split) a fixed set of candidate frames; the latent goal
cost of a candidate is minus the cosine similarity of its flattened latent to the goal's (the
planner's image-goal cost). Err@Min [m] = distance between the robot positions of the selected
(lowest-cost) candidate and of the goal; Regret [m] = Err@Min - the distance of the geometrically
closest candidate (oracle_m). Means over goals with 95% bootstrap intervals over goals.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np

from socialwm.latent.config import LatentAblationConfig
from socialwm.latent.frames import FrameTable
from socialwm.metrics import bootstrap_ci

log = logging.getLogger(__name__)
COMPONENTS = ("x", "y", "yaw")
FeaturesFn = Callable[[np.ndarray], np.ndarray]


# ------------------------------------------------------------------------------------------
# targets and metrics
# ------------------------------------------------------------------------------------------
def wrap_angle(a):
    """Angles [rad] -> (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=np.float64), 2 * np.pi)


def relative_motion(pose_i: np.ndarray, pose_j: np.ndarray) -> np.ndarray:
    """Poses (n, 3) x, y [m], yaw [rad] -> motion from i to j in i's body frame (n, 3):
    dx forward [m], dy left [m], dyaw [rad] wrapped to (-pi, pi]."""
    pose_i, pose_j = np.asarray(pose_i, np.float64), np.asarray(pose_j, np.float64)
    d = pose_j[:, :2] - pose_i[:, :2]
    c, s = np.cos(pose_i[:, 2]), np.sin(pose_i[:, 2])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                     wrap_angle(pose_j[:, 2] - pose_i[:, 2])], axis=1)


def r2_score(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Coefficient of determination per column: y, pred (n, k) -> (k,); 1 - SS_res / SS_tot."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    ss_res = np.square(y - pred).sum(axis=-2)
    ss_tot = np.square(y - y.mean(axis=-2, keepdims=True)).sum(axis=-2)
    return 1.0 - ss_res / np.maximum(ss_tot, 1e-12)


def bootstrap_r2(y: np.ndarray, pred: np.ndarray, n_boot: int, seed: int, chunk: int = 100) -> np.ndarray:
    """95% percentile-bootstrap interval of R^2 per column over rows (resampled pairs): (k, 2) [lo, hi]."""
    idx = np.random.default_rng(seed).integers(0, len(y), size=(n_boot, len(y)))
    r2 = np.concatenate([r2_score(y[idx[lo:lo + chunk]], pred[idx[lo:lo + chunk]])
                         for lo in range(0, n_boot, chunk)])                       # (n_boot, k)
    return np.quantile(r2, [0.025, 0.975], axis=0).T


def goal_ranking(cost: np.ndarray, dist_m: np.ndarray, valid: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """cost, dist_m (G, K) latent cost and physical distance [m] of each goal's candidates (valid
    marks the real ones) -> per goal (G,): err_at_min_m (distance of the lowest-cost candidate),
    oracle_m (smallest distance) and regret_m = err_at_min_m - oracle_m."""
    cost, dist_m = np.asarray(cost, np.float64), np.asarray(dist_m, np.float64)
    if valid is not None:
        cost = np.where(valid, cost, np.inf)
        dist_m = np.where(valid, dist_m, np.inf)
    rows = np.arange(len(cost))
    err = dist_m[rows, np.argmin(cost, axis=1)]
    oracle = dist_m.min(axis=1)
    return {"err_at_min_m": err, "oracle_m": oracle, "regret_m": err - oracle}


FAR_PICK_M = 1.0       # a lowest-cost candidate this far from its goal: a look-alike view, not a near one


def err_at_min_spread(err_at_min_m: np.ndarray, far_m: float = FAR_PICK_M) -> dict[str, float]:
    """What makes up Err@Min's mean over goals: its median, the share of goals whose lowest-cost candidate lies
    more than far_m from the goal (`far_pick_share`), and those goals' part of the mean (`far_pick_mean_m`: their
    errors summed over all goals, so err_at_min_m's mean minus it is what the nearer picks contribute)."""
    e = np.asarray(err_at_min_m, np.float64)
    far = e > far_m
    return {"err_at_min_median_m": float(np.median(e)), "far_pick_share": float(far.mean()),
            "far_pick_mean_m": float(e[far].sum() / len(e)), "far_pick_m": float(far_m)}


def cosine_cost(goal: np.ndarray, cand: np.ndarray) -> np.ndarray:
    """Minus the cosine similarity of flattened latents: goal (G, F), cand (G, K, F) -> (G, K)."""
    g = goal / np.maximum(np.linalg.norm(goal, axis=-1, keepdims=True), 1e-12)
    c = cand / np.maximum(np.linalg.norm(cand, axis=-1, keepdims=True), 1e-12)
    return -np.einsum("gf,gkf->gk", g, c)


# ------------------------------------------------------------------------------------------
# ridge probe
# ------------------------------------------------------------------------------------------
class _Ridge:
    """Ridge regression (no intercept; the caller centres y) for any alpha from one
    eigen-decomposition: primal on features x (n, F), or dual on a kernel (Gram) matrix (n, n)."""

    def __init__(self, y: np.ndarray, x: np.ndarray | None = None, gram: np.ndarray | None = None):
        self.dual = gram is not None
        if self.dual:
            self.s, self.q = np.linalg.eigh(np.asarray(gram, np.float64))
            self.b = self.q.T @ y                                        # (n, k)
        else:
            self.s, self.q = np.linalg.eigh((x.T @ x).astype(np.float64))
            self.b = self.q.T @ (x.T @ y).astype(np.float64)              # (F, k)
        self.s = np.maximum(self.s, 0.0)

    def predict(self, alphas, new: np.ndarray) -> np.ndarray:
        """alphas (A,) -> predictions (A, n_new, k); `new` = features (n_new, F) in the primal form,
        the kernel between the new rows and the training rows (n_new, n) in the dual form."""
        p = np.asarray(new, np.float64) @ self.q
        return np.stack([p @ (self.b / (self.s[:, None] + a)) for a in np.asarray(alphas, np.float64)])


@dataclass
class RidgeProbe:
    """Ridge regression on standardised features, one alpha per target column; kernel 'linear'
    (plain ridge) or 'rbf' (kernel ridge, exp(-gamma ||x - x'||^2), gamma = 1 / median ||x - x'||^2)."""

    mean: np.ndarray
    scale: np.ndarray
    alphas: np.ndarray          # (k,) chosen alpha per target column
    cv_mse: np.ndarray          # (A, k) cross-validated MSE of every candidate alpha
    y_mean: np.ndarray
    ridge: _Ridge               # fitted on every training row
    kernel: str
    x_train: np.ndarray | None  # standardised training features (dual form)
    gamma: float | None = None

    def _new(self, x: np.ndarray) -> np.ndarray:
        xs = ((np.asarray(x, np.float64) - self.mean) / self.scale).astype(np.float32)
        if not self.ridge.dual:
            return xs
        return _kernel(xs, self.x_train, self.kernel, self.gamma)[0]

    def predict(self, x: np.ndarray) -> np.ndarray:
        uniq = np.unique(self.alphas)
        pred = self.ridge.predict(uniq, self._new(x))                    # (U, n, k)
        cols = np.arange(len(self.alphas))
        return pred[np.searchsorted(uniq, self.alphas), :, cols].T + self.y_mean


def _kernel(xa: np.ndarray, xb: np.ndarray, kernel: str, gamma: float | None = None):
    """(kernel matrix (na, nb) float64, gamma): linear xa xb^T or RBF (gamma from the median
    squared distance when not given)."""
    lin = (xa @ xb.T).astype(np.float64)
    if kernel == "linear":
        return lin, None
    d2 = np.maximum(np.square(xa.astype(np.float64)).sum(1)[:, None] + np.square(xb.astype(np.float64)).sum(1)[None]
                    - 2 * lin, 0.0)
    if gamma is None:
        off = d2[~np.eye(len(d2), dtype=bool)] if d2.shape[0] == d2.shape[1] else d2.ravel()
        gamma = 1.0 / max(float(np.median(off)), 1e-12)
    return np.exp(-gamma * d2), gamma


def fit_ridge_cv(x: np.ndarray, y: np.ndarray, groups: np.ndarray, alphas, folds: int, seed: int,
                 kernel: str = "linear") -> RidgeProbe:
    """Fit (kernel) ridge on x (n, F), y (n, k): standardise x (training statistics), pick alpha per
    column of y by `folds`-fold CV whose folds are made of whole groups (scenes), refit on all rows.
    Linear kernel: primal when F <= n, dual otherwise (same predictions)."""
    if kernel not in ("linear", "rbf"):
        raise ValueError(f"probe kernel {kernel!r}: must be 'linear' or 'rbf'")
    x = np.asarray(x, np.float64)
    mean, scale = x.mean(axis=0), x.std(axis=0)
    scale = np.where(scale > 1e-8, scale, 1.0)
    xs = ((x - mean) / scale).astype(np.float32)
    y = np.asarray(y, np.float64)
    alphas = np.asarray(sorted(alphas), np.float64)
    uniq, group_idx = np.unique(groups, return_inverse=True)
    folds = min(folds, len(uniq))
    fold = (np.random.default_rng(seed).permutation(len(uniq)) % folds)[group_idx]
    dual = kernel == "rbf" or xs.shape[1] > xs.shape[0]
    gram, gamma = _kernel(xs, xs, kernel) if dual else (None, None)
    sq_err = np.zeros((len(alphas), y.shape[1]))
    for k in range(folds if folds >= 2 else 0):
        te, tr = np.nonzero(fold == k)[0], np.nonzero(fold != k)[0]
        y_mean = y[tr].mean(axis=0)
        if dual:
            ridge, new = _Ridge(y[tr] - y_mean, gram=gram[np.ix_(tr, tr)]), gram[np.ix_(te, tr)]
        else:
            ridge, new = _Ridge(y[tr] - y_mean, x=xs[tr]), xs[te]
        sq_err += np.square(ridge.predict(alphas, new) + y_mean - y[te]).sum(axis=1)
    cv_mse = sq_err / len(y)
    best = alphas[np.argmin(cv_mse, axis=0)] if folds >= 2 else np.full(y.shape[1], alphas[len(alphas) // 2])
    y_mean = y.mean(axis=0)
    ridge = _Ridge(y - y_mean, gram=gram) if dual else _Ridge(y - y_mean, x=xs)
    return RidgeProbe(mean=mean, scale=scale, alphas=best, cv_mse=cv_mse, y_mean=y_mean, ridge=ridge,
                      kernel=kernel, x_train=xs if dual else None, gamma=gamma)


def pair_features(z_i: np.ndarray, z_j: np.ndarray, mode: str) -> np.ndarray:
    """Flattened latents of the two frames (n, F) each -> probe input."""
    if mode == "concat":
        return np.concatenate([z_i, z_j], axis=1)
    if mode == "diff":
        return z_j - z_i
    if mode == "concat_diff":
        return np.concatenate([z_i, z_j, z_j - z_i], axis=1)
    raise ValueError(f"pair_features={mode!r}: must be concat, diff or concat_diff")


# ------------------------------------------------------------------------------------------
# the fixed pairs and goals
# ------------------------------------------------------------------------------------------
@dataclass
class ProbeSet:
    """The frame pairs and goals every representation is scored on (global frame ids)."""

    train_pairs: np.ndarray     # (n, 2) ids (i, i+g)
    train_target: np.ndarray    # (n, 3) dx, dy [m], dyaw [rad]
    train_groups: np.ndarray    # (n,) scene of each pair (the probe's CV folds hold out whole scenes)
    val_pairs: np.ndarray
    val_target: np.ndarray
    goal_ids: np.ndarray        # (G,)
    cand_ids: np.ndarray        # (G, K), padded with the goal id where invalid
    cand_valid: np.ndarray      # (G, K) bool
    cand_dist_m: np.ndarray     # (G, K) distance [m] between candidate and goal robot positions

    def frame_ids(self) -> np.ndarray:
        """Every frame id used, sorted and unique."""
        return np.unique(np.concatenate([self.train_pairs.ravel(), self.val_pairs.ravel(), self.goal_ids,
                                         self.cand_ids.ravel()]))

    def describe(self) -> dict:
        return {"n_train_pairs": int(len(self.train_pairs)), "n_pairs": int(len(self.val_pairs)),
                "n_goals": int(len(self.goal_ids)), "candidates_per_goal": float(self.cand_valid.sum(1).mean()),
                "n_frames": int(len(self.frame_ids()))}


def _sample_pairs(table: FrameTable, split: str, gaps, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """Up to n distinct pairs (i, i+g) inside the episodes of `split` -> (pairs (n, 2), episode (n,))."""
    pairs, groups = [], []
    for e in table.episodes(split):
        lo, hi = int(table.ep_lo[e]), int(table.ep_hi[e])
        for g in gaps:
            i = np.arange(lo, hi - g)
            pairs.append(np.stack([i, i + g], axis=1))
            groups.append(np.full(len(i), e))
    if not pairs or not sum(len(p) for p in pairs):
        raise ValueError(f"no frame pairs with gaps {list(gaps)} in the '{split}' episodes; lower latent.pair_gaps")
    pairs, groups = np.concatenate(pairs), np.concatenate(groups)
    sel = rng.permutation(len(pairs))[:n]
    return pairs[sel], groups[sel]


def _sample_goals(table: FrameTable, cfg: LatentAblationConfig, rng):
    """Goal frames of the val split and their candidate frames (see LatentAblationConfig)."""
    episodes = table.episodes("val")
    pools: dict = {}
    if cfg.candidate_source == "scene":
        by_scene: dict[str, list[int]] = {}
        for e in episodes:
            by_scene.setdefault(str(table.ep_scene[e]), []).append(int(e))
        for e in episodes:
            others = [o for o in by_scene[str(table.ep_scene[e])] if o != e]
            pools[int(e)] = (np.concatenate([np.arange(table.ep_lo[o], table.ep_hi[o]) for o in others])
                             if others else np.zeros(0, np.int64))
    goal_frames = np.concatenate([np.arange(table.ep_lo[e], table.ep_hi[e]) for e in episodes])
    goal_ep = np.concatenate([np.full(int(table.ep_hi[e] - table.ep_lo[e]), e) for e in episodes])
    order = rng.permutation(len(goal_frames))
    goals, cands = [], []
    for n in order:
        if len(goals) >= cfg.goals:
            break
        g, e = int(goal_frames[n]), int(goal_ep[n])
        if cfg.candidate_source == "scene":
            pool = pools[e]
        else:
            frames = np.arange(table.ep_lo[e], table.ep_hi[e])
            pool = frames[np.abs(frames - g) >= cfg.candidate_min_gap]
        if len(pool) < 2:
            continue
        goals.append(g)
        cands.append(rng.choice(pool, size=min(cfg.goal_candidates, len(pool)), replace=False))
    if not goals:
        raise ValueError(f"no val goal has 2 or more candidate frames (candidate_source={cfg.candidate_source!r}); "
                         f"collect more val episodes per scene or use candidate_source: episode")
    k = max(len(c) for c in cands)
    cand_ids = np.array([np.pad(c, (0, k - len(c)), constant_values=g) for g, c in zip(goals, cands)], np.int64)
    valid = np.array([np.arange(k) < len(c) for c in cands])
    goal_ids = np.asarray(goals, np.int64)
    dist = np.linalg.norm(table.robot[cand_ids][..., :2] - table.robot[goal_ids][:, None, :2], axis=-1)
    return goal_ids, cand_ids, valid, dist


def make_probe_set(table: FrameTable, cfg: LatentAblationConfig) -> ProbeSet:
    """Draw the pairs and goals (seeded by cfg.seed)."""
    rng = np.random.default_rng([cfg.seed, 6])
    train_pairs, train_ep = _sample_pairs(table, "train", cfg.pair_gaps, cfg.probe_train_pairs, rng)
    val_pairs, _ = _sample_pairs(table, "val", cfg.pair_gaps, cfg.probe_val_pairs, rng)
    goal_ids, cand_ids, valid, dist = _sample_goals(table, cfg, rng)
    target = lambda p: relative_motion(table.robot[p[:, 0]], table.robot[p[:, 1]])
    return ProbeSet(train_pairs=train_pairs, train_target=target(train_pairs), train_groups=table.ep_scene[train_ep],
                    val_pairs=val_pairs, val_target=target(val_pairs), goal_ids=goal_ids, cand_ids=cand_ids,
                    cand_valid=valid, cand_dist_m=dist)


# ------------------------------------------------------------------------------------------
# one representation
# ------------------------------------------------------------------------------------------
def evaluate_representation(name: str, features_fn: FeaturesFn, probe_set: ProbeSet, cfg: LatentAblationConfig) -> dict:
    """Score one representation on the fixed pairs and goals.

    features_fn: global frame ids (n,) -> latents (n, ...) (flattened here). Returns
    {R2_x, R2_y, R2_yaw, err_at_min_m, regret_m, oracle_m, err_at_min_spread's keys, ci95: {same keys: [lo, hi]},
    n_pairs, n_train_pairs, n_goals, feature_dim, probe: {kernel, pair_features, alpha: {x, y, yaw}}}."""
    ids = probe_set.frame_ids()
    feats = np.asarray(features_fn(ids), dtype=np.float32).reshape(len(ids), -1)
    if not np.isfinite(feats).all():
        raise ValueError(f"{name}: non-finite latents")
    at = lambda frame_ids: feats[np.searchsorted(ids, frame_ids)]
    ps = probe_set
    x_tr = pair_features(at(ps.train_pairs[:, 0]), at(ps.train_pairs[:, 1]), cfg.pair_features)
    x_va = pair_features(at(ps.val_pairs[:, 0]), at(ps.val_pairs[:, 1]), cfg.pair_features)
    probe = fit_ridge_cv(x_tr, ps.train_target, ps.train_groups, cfg.ridge_alphas, cfg.cv_folds, cfg.seed,
                         cfg.probe_kernel)
    pred = probe.predict(x_va)
    r2 = r2_score(ps.val_target, pred)
    r2_ci = bootstrap_r2(ps.val_target, pred, cfg.bootstrap, cfg.seed)
    cost = cosine_cost(at(ps.goal_ids), at(ps.cand_ids.ravel()).reshape(*ps.cand_ids.shape, -1))
    rank = goal_ranking(cost, ps.cand_dist_m, ps.cand_valid)
    out = {f"R2_{c}": float(r2[k]) for k, c in enumerate(COMPONENTS)}
    out.update({key: float(rank[key].mean()) for key in ("err_at_min_m", "regret_m", "oracle_m")})
    out.update(err_at_min_spread(rank["err_at_min_m"]))
    ci = {f"R2_{c}": [float(r2_ci[k, 0]), float(r2_ci[k, 1])] for k, c in enumerate(COMPONENTS)}
    for key in ("err_at_min_m", "regret_m"):
        ci[key] = list(bootstrap_ci(rank[key], n_boot=cfg.bootstrap, seed=cfg.seed))
    out.update({"ci95": ci, "n_pairs": int(len(ps.val_pairs)), "n_train_pairs": int(len(ps.train_pairs)),
                "n_goals": int(len(ps.goal_ids)), "feature_dim": int(feats.shape[1]),
                "probe": {"kernel": cfg.probe_kernel, "pair_features": cfg.pair_features,
                          "alpha": {c: float(a) for c, a in zip(COMPONENTS, probe.alphas)}}})
    log.info("latent %s: R2 x %.2f y %.2f yaw %.2f | Err@Min %.3f m Regret %.3f m (oracle %.3f m), F=%d",
             name, out["R2_x"], out["R2_y"], out["R2_yaw"], out["err_at_min_m"], out["regret_m"], out["oracle_m"],
             feats.shape[1])
    return out
