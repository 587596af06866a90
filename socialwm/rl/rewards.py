"""The rows' reward functions, one StepEvent in, one float out (the released methods' rewards, docs/method.md).

`habitat`: habitat-lab's point-nav reward (minus the change in geodesic distance, -0.01 a step, +2.5 on success).
`falcon`: Falcon's MultiAgentNavReward: -0.002 a step, 1.5 x the decrease in geodesic distance, +10 on success,
while the goal is more than 2 m away -0.003 exp(-d / 2) for each human within 2 m and, for each human the first
of whose next 5 path points within 0.05 m of the robot is point t, -0.0005 / (1 + t); -0.015 on human contact,
-0.005 on wall contact. NavThinker trains on Falcon's reward.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

HABITAT_SLACK = -0.01
HABITAT_SUCCESS = 2.5
FALCON_SLACK = -0.002
FALCON_DISTANCE = 1.5
FALCON_SUCCESS = 10.0
FALCON_SOCIAL_RADIUS_M = 2.0
FALCON_SOCIAL = -0.003
FALCON_GOAL_FAR_M = 2.0
FALCON_PATH = -0.0005
FALCON_COLLISION = -0.015
FALCON_WALL = -0.005


@dataclass
class StepEvent:
    """One step's outcome: geodesic distance to the goal before and after [m], success (the goal radius
    reached), collision (a human within the contact distance), wall_contact, goal_dist (straight-line
    distance to the goal after the step [m]); for Falcon's social terms human_dists (N,) [m] and path_hit
    (N,) (socialwm.rl.env.privileged), None when the row does not need them."""

    geo_prev: float
    geo_new: float
    success: bool
    collision: bool
    wall_contact: bool
    goal_dist: float
    human_dists: np.ndarray | None = None
    path_hit: np.ndarray | None = None


def geodesic_decrease(ev: StepEvent) -> float:
    """geo_prev - geo_new, 0 where either is not finite (the robot's centre off the navigation graph)."""
    d = ev.geo_prev - ev.geo_new
    return d if math.isfinite(d) else 0.0


def habitat(ev: StepEvent) -> float:
    return geodesic_decrease(ev) + HABITAT_SLACK + HABITAT_SUCCESS * ev.success


def falcon(ev: StepEvent) -> float:
    r = FALCON_SLACK + FALCON_DISTANCE * geodesic_decrease(ev) + FALCON_SUCCESS * ev.success
    if ev.goal_dist > FALCON_GOAL_FAR_M:          # (a term with no human in it adds 0: skipped)
        if ev.human_dists is not None and len(ev.human_dists):
            d = np.asarray(ev.human_dists, np.float64)
            near = d[d < FALCON_SOCIAL_RADIUS_M]
            if len(near):
                r += FALCON_SOCIAL * float(np.exp(-near / 2.0).sum())
        if ev.path_hit is not None and len(ev.path_hit):
            hits = np.asarray(ev.path_hit)
            hits = hits[hits >= 0]
            if len(hits):
                r += FALCON_PATH * float((1.0 / (1.0 + hits)).sum())
    r += FALCON_COLLISION * ev.collision + FALCON_WALL * ev.wall_contact
    return r


REWARDS = {"ppo_pointnav": habitat, "falcon": falcon, "navthinker": falcon}
