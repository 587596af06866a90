"""Difficulty calibration: how often do simple controllers hit a human in evaluation mode?

The episodes must be hard enough that ignoring people is costly (the paper's A* collides in
54.8% of Social-HM3D episodes) while a robot that stands still is rarely hit. Both figures use
the one metrics module and the same episodes.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from socialwm.metrics import aggregate, episode_metrics


def rollout(env, controller, seed: int, scene_index: int) -> dict:
    """Run one evaluation episode with `controller(info) -> action`; returns its metrics."""
    _, info = env.reset(seed=seed, options={"scene_index": scene_index})
    geodesic_m = float(info["route_length_m"])  # string-pulled shortest path: SPL's l
    robot, humans = [info["robot_pose"]], [info["humans"]]
    while True:
        _, _, terminated, truncated, info = env.step(controller(info))
        robot.append(info["robot_pose"])
        humans.append(info["humans"])
        if terminated or truncated:
            break
    ep = env.unwrapped.cfg.episode
    return episode_metrics(np.asarray(robot), np.asarray(humans, dtype=float).reshape(len(robot), -1, 2),
                           np.asarray(info["goal"]), geodesic_m, success_radius_m=ep.success_radius_m,
                           collision_dist_m=ep.collision_dist_m, personal_space_m=ep.personal_space_m,
                           max_steps=ep.max_steps)


def calibrate(sim_cfg, n_episodes: int, seed: int = 0, split: str = "test") -> dict:
    """Human-collision rate of the route follower (A* controller) and of standing still."""
    from socialwm.baselines.route_follower import RouteFollower
    from socialwm.sim.env import SocialNavEnv

    cfg = dataclasses.replace(sim_cfg, split=split)
    env = SocialNavEnv(cfg, mode="eval", render_obs=False)  # controllers here need no camera
    follower = RouteFollower(cfg.robot)
    still = np.zeros(3, np.float32)
    results = {"route_follower": [], "stand_still": []}
    for i in range(n_episodes):
        episode_seed = 10_000 * (seed + 1) + i
        follower.reset()
        results["route_follower"].append(rollout(env, follower.act, episode_seed, i % cfg.n_scenes))
        results["stand_still"].append(rollout(env, lambda info: still, episode_seed, i % cfg.n_scenes))
    env.close()
    agg = {name: aggregate(rows, seed=seed) for name, rows in results.items()}
    return dict(
        family=cfg.family, split=split, episodes=n_episodes,
        route_follower_hcoll=agg["route_follower"]["H-Coll"],
        route_follower_ci95=agg["route_follower"]["ci95"]["H-Coll"],
        route_follower_sr=agg["route_follower"]["SR"],
        stand_still_hcoll=agg["stand_still"]["H-Coll"],
        stand_still_ci95=agg["stand_still"]["ci95"]["H-Coll"],
        robot_clearance_m=cfg.humans.robot_clearance_m,
    )
