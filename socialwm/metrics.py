"""Navigation metrics (docs/metrics.md): the one implementation every method is scored with.

Time convention used throughout. An episode log has frames 0..T: frame 0 is the start state and
frame t (t >= 1) is the state reached by step t (the t-th action). The robot is "at step t" in
frame t. Events are tested frame by frame on frames 0..min(T, max_steps):

- success step s: first frame with ||robot_xy - goal|| <= success_radius_m;
- collision step c: first frame with some human centre at distance < collision_dist_m.

The episode ends at the first of the two; a collision at the same frame as the goal is reached
wins (success needs no collision at or before its step). With neither, it is a timeout ending at
frame min(T, max_steps) (this includes logs cut short before max_steps). Everything after the end
frame is ignored. Human positions that are NaN (padding, or a human not present) are ignored.

`episode_metrics` scores one episode, `metrics_from_npz` scores a logged episode (docs/artifacts.md),
`aggregate` turns a list of episodes into the metrics.json rates with 95% bootstrap intervals.
`nearest_human_distance` is the robot-to-nearest-human distance every figure and subset uses.
`auroc` (with `auroc_interval`, `roc_curve`) scores a residual or a cost against blocked / free labels.
`goal_approach`, `node_progress`, `approach_from_npz`, `aggregate_approach` and `progress_curve` give the
image-goal diagnostics' closest approach, SR at wider radii and route progress (docs/metrics.md).
"""

from __future__ import annotations

import math
import os
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from socialwm import io

# metrics.json rate key -> per-episode key it is the mean of.
RATE_KEYS: dict[str, str] = {
    "SR": "success",
    "SPL": "spl",
    "PSC": "psc",
    "H-Coll": "collision",
    "timeout": "timeout",
}


def _first_true(mask: np.ndarray) -> int | None:
    """Index of the first True in a 1-D bool array, or None."""
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def _check_positive(name: str, value: float) -> None:
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def nearest_human_distance(robot: np.ndarray, humans: np.ndarray) -> np.ndarray:
    """(T,) centre distance [m] from the robot to its nearest human in each frame, inf where nobody is.

    robot: (T, 2+) x_m, y_m[, yaw_rad]; humans: (T, N, 2) centres in metres, N may be 0, NaN = absent.
    Computed in the inputs' dtype."""
    dist_m = np.linalg.norm(humans - robot[:, None, :2], axis=-1)           # (T, N), NaN = absent
    return np.where(np.isnan(dist_m), np.inf, dist_m).min(axis=1, initial=np.inf)


def episode_metrics(
    robot: np.ndarray,
    humans: np.ndarray,
    goal: np.ndarray,
    geodesic_length_m: float,
    *,
    success_radius_m: float = 0.2,
    collision_dist_m: float = 0.55,
    personal_space_m: float = 1.0,
    max_steps: int = 500,
    wall_contact: np.ndarray | None = None,
) -> dict:
    """Metrics of one episode (time convention in the module docstring).

    Args:
        robot: (T+1, 3) poses x_m, y_m, yaw_rad for frames 0..T (yaw is not used).
        humans: (T+1, N, 2) human centres in metres, N may be 0; NaN entries are ignored.
        goal: (2,) goal position in metres.
        geodesic_length_m: l, shortest (robot-radius-inflated) path length start to goal, >= 0.
        wall_contact: optional (T,) bool, entry t-1 true when step t touched a wall.

    Returns a dict:
        success, collision, timeout (bool, exactly one true);
        steps (int): end frame index = number of steps taken until the episode ended;
        path_length_m: p, sum of xy displacements over steps 1..steps;
        spl: S * l / max(p, l); when max(p, l) == 0 (started on the goal) it is S;
        psc: fraction of the steps 1..steps whose resulting frame has every human
            >= personal_space_m away (frame 0 is not a step and is excluded; if steps == 0 it is
            taken on frame 0 alone); 1.0 when no human is present;
        min_human_dist_m: smallest robot-human centre distance over frames 0..steps, NaN when no
            human is present in those frames;
        wall_contact_steps (int): steps 1..steps with wall contact; NaN when wall_contact is None.
    """
    robot = np.asarray(robot, dtype=np.float64)
    humans = np.asarray(humans, dtype=np.float64)
    goal = np.asarray(goal, dtype=np.float64)
    if robot.ndim != 2 or robot.shape[1] != 3 or robot.shape[0] < 1:
        raise ValueError(f"robot must have shape (T+1, 3), got {robot.shape}")
    n_frames = robot.shape[0]
    if not np.all(np.isfinite(robot[:, :2])):
        raise ValueError("robot positions must be finite (no NaN/inf)")
    if humans.ndim == 2 and humans.shape == (n_frames, 0):  # (T+1, 0) from an empty log
        humans = humans.reshape(n_frames, 0, 2)
    if humans.ndim != 3 or humans.shape[0] != n_frames or humans.shape[2] != 2:
        raise ValueError(f"humans must have shape ({n_frames}, N, 2) to match robot, got {humans.shape}")
    if goal.shape != (2,) or not np.all(np.isfinite(goal)):
        raise ValueError(f"goal must be a finite (2,) array, got shape {goal.shape}")
    geodesic_length_m = float(geodesic_length_m)
    if not (np.isfinite(geodesic_length_m) and geodesic_length_m >= 0):
        raise ValueError(f"geodesic_length_m must be finite and >= 0, got {geodesic_length_m!r}")
    for name, value in (("success_radius_m", success_radius_m), ("collision_dist_m", collision_dist_m),
                        ("personal_space_m", personal_space_m)):
        _check_positive(name, value)
    if int(max_steps) != max_steps or max_steps < 0:
        raise ValueError(f"max_steps must be an integer >= 0, got {max_steps!r}")
    if wall_contact is not None:
        wall_contact = np.asarray(wall_contact).astype(bool)
        if wall_contact.shape != (n_frames - 1,):
            raise ValueError(f"wall_contact must have shape ({n_frames - 1},), got {wall_contact.shape}")

    xy = robot[:, :2]
    goal_dist_m = np.linalg.norm(xy - goal, axis=1)                          # (T+1,)
    nearest_human_m = nearest_human_distance(robot, humans)                  # (T+1,), inf = nobody

    horizon = min(n_frames - 1, int(max_steps))
    success_step = _first_true(goal_dist_m[: horizon + 1] <= success_radius_m)
    collision_step = _first_true(nearest_human_m[: horizon + 1] < collision_dist_m)
    collision = collision_step is not None and (success_step is None or collision_step <= success_step)
    success = not collision and success_step is not None
    end = collision_step if collision else (success_step if success else horizon)

    step_len_m = np.linalg.norm(np.diff(xy, axis=0), axis=1)                 # (T,)
    path_length_m = float(step_len_m[:end].sum())
    denom_m = max(path_length_m, geodesic_length_m)
    spl = float(success) * (geodesic_length_m / denom_m if denom_m > 0 else 1.0)

    psc_frames = nearest_human_m[1 : end + 1] if end >= 1 else nearest_human_m[:1]
    psc = float(np.mean(psc_frames >= personal_space_m))
    min_dist_m = float(nearest_human_m[: end + 1].min())
    wall_steps = int(np.count_nonzero(wall_contact[:end])) if wall_contact is not None else math.nan

    return {
        "success": bool(success),
        "collision": bool(collision),
        "timeout": bool(not success and not collision),
        "steps": int(end),
        "path_length_m": path_length_m,
        "spl": float(spl),
        "psc": psc,
        "min_human_dist_m": min_dist_m if np.isfinite(min_dist_m) else math.nan,
        "wall_contact_steps": wall_steps,
    }


def metrics_from_npz(path: str | os.PathLike, **thresholds) -> dict:
    """Recompute `episode_metrics` from a per-episode log `episodes/<episode_id>.npz`.

    The npz holds robot (T+1, 3), humans (T+1, N, 2), actions (T, 3) nominal, goal (2,), scene id,
    and also geodesic_length_m (scalar, metres), which SPL needs; wall_contact (T,) bool is read
    when present. `thresholds` are passed on to `episode_metrics` (success_radius_m, ...).
    """
    required = ("robot", "humans", "goal", "geodesic_length_m")
    data = io.load_npz(path, "episode log")  # one-line ArtifactError (a ValueError) when unreadable
    missing = [key for key in required if key not in data]
    if missing:
        raise io.artifact_error(path, f"episode log lacks key(s) {missing}")
    actions = data.get("actions")
    if actions is not None and actions.shape[:1] != (data["robot"].shape[0] - 1,):
        raise ValueError(f"{path}: actions has {actions.shape[0]} steps but robot has {data['robot'].shape[0]} frames")
    return episode_metrics(
        data["robot"], data["humans"], data["goal"], float(data["geodesic_length_m"]),
        wall_contact=data.get("wall_contact"), **thresholds,
    )


def _bootstrap_indices(n: int, n_boot: int, seed: int) -> np.ndarray:
    """(n_boot, n) episode indices drawn with replacement, from a seeded generator."""
    if int(n_boot) != n_boot or n_boot < 1:
        raise ValueError(f"n_boot must be an integer >= 1, got {n_boot!r}")
    return np.random.default_rng(seed).integers(0, n, size=(int(n_boot), n))


def _percentile_ci(values: np.ndarray, idx: np.ndarray, alpha: float) -> np.ndarray:
    """(k, 2) percentile intervals of the mean of each column of values (n, k) over resamples idx."""
    boot_means = values[idx].mean(axis=1)                                    # (n_boot, k)
    ci = np.quantile(boot_means, [alpha / 2, 1 - alpha / 2], axis=0).T       # (k, 2)
    # Resampled means lie in [min, max] exactly; clip away float round-off so that identical
    # episodes give the degenerate interval [x, x].
    return np.clip(ci, values.min(axis=0)[:, None], values.max(axis=0)[:, None])


def bootstrap_ci(values: Sequence[float], n_boot: int = 1000, seed: int = 0,
                 alpha: float = 0.05) -> tuple[float, float]:
    """Percentile bootstrap (1 - alpha) interval [lo, hi] of the mean of values (n,), over episodes."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        raise ValueError(f"values must be a non-empty 1-D sequence, got shape {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("values must be finite (no NaN/inf)")
    if not 0 < alpha < 1:
        raise ValueError(f"alpha must be in (0, 1), got {alpha!r}")
    lo, hi = _percentile_ci(values[:, None], _bootstrap_indices(values.size, n_boot, seed), alpha)[0]
    return float(lo), float(hi)


def _json_float(value: float) -> float | None:
    """float, or None (JSON null) when undefined."""
    return float(value) if np.isfinite(value) else None


def aggregate(per_episode: Sequence[Mapping] | pd.DataFrame, n_boot: int = 1000, seed: int = 0) -> dict:
    """metrics.json body (docs/artifacts.md) from `episode_metrics` dicts (or a DataFrame of them).

    Returns episodes (int); SR, SPL, PSC, H-Coll, timeout: means over episodes in [0, 1];
    ci95: the same keys -> [lo, hi], one percentile bootstrap over episodes (one seeded (n_boot, n)
    resampling shared by all rates); min_human_dist_m: median over episodes that had humans;
    path_length_m, wall_contact_steps: means (NaN entries skipped). An undefined value (no episode
    with humans, no wall-contact record) is None, i.e. null in JSON.
    """
    frame = per_episode if isinstance(per_episode, pd.DataFrame) else pd.DataFrame(list(per_episode))
    if len(frame) == 0:
        raise ValueError("aggregate needs at least one episode, got none")
    needed = list(RATE_KEYS.values()) + ["min_human_dist_m", "path_length_m", "wall_contact_steps"]
    missing = [key for key in needed if key not in frame.columns]
    if missing:
        raise ValueError(f"per-episode metrics lack key(s) {missing}; build them with episode_metrics")

    rates = frame[list(RATE_KEYS.values())].to_numpy(dtype=np.float64)     # (n, 5)
    if not np.all(np.isfinite(rates)):
        raise ValueError(f"per-episode {list(RATE_KEYS.values())} must be finite")
    means = np.clip(rates.mean(axis=0), rates.min(axis=0), rates.max(axis=0))
    ci = _percentile_ci(rates, _bootstrap_indices(len(frame), n_boot, seed), alpha=0.05)

    def nan_stat(key: str, stat) -> float | None:
        column = frame[key].to_numpy(dtype=np.float64)
        column = column[np.isfinite(column)]
        return _json_float(stat(column)) if column.size else None

    out: dict = {"episodes": int(len(frame))}
    out.update({key: float(m) for key, m in zip(RATE_KEYS, means)})
    out["ci95"] = {key: [float(lo), float(hi)] for key, (lo, hi) in zip(RATE_KEYS, ci)}
    out["min_human_dist_m"] = nan_stat("min_human_dist_m", np.median)
    out["path_length_m"] = nan_stat("path_length_m", np.mean)
    out["wall_contact_steps"] = nan_stat("wall_contact_steps", np.mean)
    return out


# ------------------------------------------------------------------------------------------------
# blocked / free scores: AUROC
# ------------------------------------------------------------------------------------------------
def auroc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """Area under the ROC curve of scores (n,) for labels (n,) bool (True = positive, e.g. blocked):
    the Mann-Whitney U with average ranks for ties (a tie counts one half), divided by n_pos * n_neg.
    None when one class is empty."""
    scores, labels = np.asarray(scores, np.float64), np.asarray(labels, bool)
    n_pos, n_neg = int(labels.sum()), int((~labels).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    _, first, counts = np.unique(scores[order], return_index=True, return_counts=True)
    ranks[order] = np.repeat(first + (counts - 1) / 2.0 + 1.0, counts)      # average rank over ties
    return float((ranks[labels].sum() - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


def auroc_interval(scores: np.ndarray, labels: np.ndarray, groups: np.ndarray, n_boot: int,
                   seed: int = 0) -> tuple[float | None, list | None]:
    """(AUROC, its 95% percentile bootstrap interval [lo, hi]) with whole groups (n,) resampled (e.g.
    episodes: draw len(groups) groups with replacement, n_boot times, from default_rng(seed)).
    The interval is None when n_boot is 0 or no resample holds both classes."""
    point = auroc(scores, labels)
    if point is None or n_boot <= 0:
        return point, None
    keys, inv = np.unique(groups, return_inverse=True)
    members = [np.flatnonzero(inv == j) for j in range(len(keys))]
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(n_boot):
        idx = np.concatenate([members[j] for j in rng.integers(0, len(keys), len(keys))])
        a = auroc(scores[idx], labels[idx])
        if a is not None:
            draws.append(a)
    return point, [float(np.quantile(draws, 0.025)), float(np.quantile(draws, 0.975))] if draws else None


def roc_curve(scores: np.ndarray, labels: np.ndarray, points: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """(fpr, tpr) at up to `points` thresholds, for plotting."""
    scores, labels = np.asarray(scores, np.float64), np.asarray(labels, bool)
    order = np.argsort(-scores, kind="mergesort")
    tp = np.cumsum(labels[order]) / max(labels.sum(), 1)
    fp = np.cumsum(~labels[order]) / max((~labels).sum(), 1)
    idx = np.unique(np.linspace(0, len(scores) - 1, min(points, len(scores))).astype(int))
    return np.concatenate([[0.0], fp[idx]]), np.concatenate([[0.0], tp[idx]])


# ------------------------------------------------------------------------------------------------
# goal approach at other radii and subgoal progress (image-goal diagnostics)
# ------------------------------------------------------------------------------------------------
APPROACH_RADII_M: tuple[float, ...] = (0.5, 1.0)


def approach_key(radius_m: float) -> str:
    """Rate name of 'closest approach within radius_m', e.g. 0.5 -> 'SR@0.5', 1 -> 'SR@1.0'."""
    text = f"{float(radius_m):g}"
    return f"SR@{text}" if "." in text or "e" in text else f"SR@{text}.0"


def goal_approach(robot: np.ndarray, goal: np.ndarray, end_step: int, radii_m: Sequence[float] = APPROACH_RADII_M
                  ) -> dict:
    """Closest approach to the final goal over frames 0..end_step (the episode's end frame, as
    `episode_metrics` returns it in 'steps'; frames after it are ignored like every other metric).

    robot (T+1, 2+) poses [m]; goal (2,) [m]. Returns closest_goal_m (min over those frames of the
    robot-goal distance [m]) and, per radius r, approach_key(r) -> bool: closest_goal_m <= r (the
    robot came within r of the goal at least once before the episode ended; a later collision does
    not undo it, unlike the headline SR)."""
    robot = np.asarray(robot, np.float64)
    end = int(end_step)
    if robot.ndim != 2 or robot.shape[1] < 2 or not 0 <= end < robot.shape[0]:
        raise ValueError(f"robot must be (T+1, 2+) with end_step in [0, T], got {robot.shape}, {end_step!r}")
    dist = np.linalg.norm(robot[: end + 1, :2] - np.asarray(goal, np.float64)[:2], axis=1)
    closest = float(dist.min())
    out: dict = {"closest_goal_m": closest}
    for r in radii_m:
        _check_positive("radius_m", r)
        out[approach_key(r)] = bool(closest <= r)
    return out


def node_progress(robot: np.ndarray, route: np.ndarray, spacing_m: float, end_step: int,
                  subgoal_index: np.ndarray | None = None) -> dict:
    """Progress along the topological memory (socialwm.eval.topomap): the memory replayed on the
    robot's positions of frames 0..end_step, as the policy tracks it. Returns

    current (end_step+1,) int: the memory's current node at each frame (monotone; the subgoal is the
    next node); share (end_step+1,): current / (N - 1), the share of route nodes passed (1.0 at the
    goal node; 1.0 when the route has one node); n_nodes N; and, when the log's subgoal_index (T,)
    is given (the policy's per-step subgoal; -1 = the final goal), index_mismatch: the steps t <
    end_step (or len(subgoal_index)) whose logged subgoal differs from min(current[t] + 1, N - 1)."""
    from socialwm.eval.topomap import TopologicalMemory

    robot = np.asarray(robot, np.float64)
    end = int(end_step)
    memory = TopologicalMemory.from_route(np.asarray(route, np.float64), spacing_m)
    current = np.array([memory.current_node(robot[t, :2]) for t in range(end + 1)], np.int64)
    n = len(memory)
    share = current / (n - 1) if n > 1 else np.ones(len(current))
    out = {"current": current, "share": share.astype(np.float64), "n_nodes": n}
    if subgoal_index is not None:
        logged = np.asarray(subgoal_index).reshape(-1)
        m = min(len(logged), end)
        if m and np.all(logged[:m] >= 0):
            out["index_mismatch"] = int(np.count_nonzero(logged[:m] != np.minimum(current[:m] + 1, n - 1)))
    return out


def approach_from_npz(path: str | os.PathLike, spacing_m: float | None = None,
                      radii_m: Sequence[float] = APPROACH_RADII_M, **thresholds) -> dict:
    """`goal_approach` (and, with spacing_m, `node_progress`'s share under 'progress') of a logged
    episode; the end frame is `metrics_from_npz`'s with the same thresholds. Returns the
    `episode_metrics` dict with those keys added."""
    row = metrics_from_npz(path, **thresholds)
    data = io.load_npz(path, "episode log")
    row.update(goal_approach(data["robot"], data["goal"], row["steps"], radii_m))
    if spacing_m is not None and "route" in data:
        prog = node_progress(data["robot"], data["route"], spacing_m, row["steps"], data.get("subgoal_index"))
        row["progress"] = prog["share"]
        row["n_nodes"] = prog["n_nodes"]
        if "index_mismatch" in prog:
            row["subgoal_index_mismatch"] = prog["index_mismatch"]
    return row


def aggregate_approach(rows: Sequence[Mapping], radii_m: Sequence[float] = APPROACH_RADII_M,
                       n_boot: int = 1000, seed: int = 0) -> dict:
    """SR (the headline, at the success radius) and approach_key(r) for each radius: means over episodes
    with 95% percentile bootstrap intervals from one seeded (n_boot, n) resampling, as `aggregate`
    draws; closest_goal_m: the median (and its interval, from the same resamples) over episodes."""
    if not rows:
        raise ValueError("aggregate_approach needs at least one episode, got none")
    keys = ["success"] + [approach_key(r) for r in radii_m]
    values = np.array([[float(row[k]) for k in keys] for row in rows], np.float64)       # (n, k)
    idx = _bootstrap_indices(len(rows), n_boot, seed)
    ci = _percentile_ci(values, idx, alpha=0.05)
    closest = np.array([float(row["closest_goal_m"]) for row in rows])
    med_boot = np.median(closest[idx], axis=1)
    out: dict = {"episodes": len(rows)}
    names = ["SR"] + keys[1:]
    out.update({name: float(v) for name, v in zip(names, values.mean(axis=0))})
    out["closest_goal_m"] = float(np.median(closest))
    out["ci95"] = {name: [float(lo), float(hi)] for name, (lo, hi) in zip(names, ci)}
    out["ci95"]["closest_goal_m"] = [float(np.quantile(med_boot, 0.025)), float(np.quantile(med_boot, 0.975))]
    return out


def progress_curve(shares: Sequence[np.ndarray], successes: Sequence[bool], steps: int) -> np.ndarray:
    """(steps+1,) mean over episodes of the share of route nodes passed at frames 0..steps; an episode
    that ended holds its last share (1.0 after a success)."""
    curve = np.zeros(int(steps) + 1)
    for share, ok in zip(shares, successes):
        share = np.asarray(share, np.float64)
        full = np.full(len(curve), 1.0 if ok else float(share[-1]))
        full[: min(len(share), len(curve))] = share[: len(curve)]
        curve += full
    return curve / max(len(shares), 1)
