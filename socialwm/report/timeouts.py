"""Timeouts by cause, read from the episode logs (the report's failure section; docs/metrics.md).

A timeout (the episode ran to `max_steps`, no success, no collision) is put in the first class that
fits, from the robot's path, its own per-step logs and the pedestrians' logged positions (these are
the evaluator's, never the robot's):

- `standoff`: the robot stood still (moved < 1 cm a step) for at least `STANDOFF_STEPS` steps in a
  row with a pedestrian within `STANDOFF_M` of it most of that time: a doorway or corridor deadlock,
  each waiting for the other;
- `no_admissible`: no admissible candidate at `NO_ADMISSIBLE_SHARE` of its steps or more, without
  such a standoff (the world model imagines blocks where no pedestrian stands);
- `wandering`: the rest: the robot moved but did not reach the goal in time.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

STANDOFF_STEPS = 20
STANDOFF_M = 1.5
NO_ADMISSIBLE_SHARE = 0.3
CAUSES = ("standoff", "no_admissible", "wandering")
CAUSE_LABELS = {"standoff": "pedestrian standoff (doorway / corridor deadlock)",
                "no_admissible": "no admissible candidate, no pedestrian near", "wandering": "wandering"}


def longest_run(mask: np.ndarray) -> tuple[int, int]:
    """(start, length) of the longest run of True in a 1-D bool array ((0, 0) when none)."""
    best, start = (0, 0), None
    for i, v in enumerate(np.append(np.asarray(mask, bool), False)):
        if v and start is None:
            start = i
        elif not v and start is not None:
            best = max(best, (start, i - start), key=lambda r: r[1])
            start = None
    return best


def timeout_cause(log: dict) -> str | None:
    """The cause of a timeout episode (`CAUSES`), None for an episode that did not time out."""
    if bool(log["env_success"]) or bool(log["env_collision"]) or not bool(log["env_truncated"]):
        return None
    robot, humans = np.asarray(log["robot"], np.float64), np.asarray(log["humans"], np.float64)
    still = np.hypot(*np.diff(robot[:, :2], axis=0).T) < 0.01                      # (T,)
    start, length = longest_run(still)
    if length >= STANDOFF_STEPS and humans.shape[1]:
        d = np.linalg.norm(humans[start:start + length, :, :] - robot[start:start + length, None, :2], axis=-1)
        if np.mean(np.nanmin(d, axis=1) < STANDOFF_M) >= 0.5:
            return "standoff"
    fallback = np.asarray(log.get("fallback", np.zeros(0, bool)), bool)
    if fallback.size and fallback.mean() >= NO_ADMISSIBLE_SHARE:
        return "no_admissible"
    return "wandering"


def timeout_counts(eval_dir) -> dict:
    """{'episodes': n, 'timeouts': t, cause: count} over a run folder's episode logs."""
    counts = {"episodes": 0, "timeouts": 0, **{c: 0 for c in CAUSES}}
    for path in sorted(Path(eval_dir, "episodes").glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            log = {k: z[k] for k in ("robot", "humans", "env_success", "env_collision", "env_truncated")}
            if "fallback" in z.files:
                log["fallback"] = z["fallback"]
        counts["episodes"] += 1
        cause = timeout_cause(log)
        if cause is not None:
            counts["timeouts"] += 1
            counts[cause] += 1
    return counts
