"""The A* baseline: follow the geodesic (A*-planned, string-pulled) route to the final goal with
the pure-pursuit RouteFollower, ignoring humans. The same controller serves every position goal
setting (final_position, position_subgoal): it always follows the route to the final goal."""
from __future__ import annotations

import numpy as np

from socialwm.baselines.route_follower import RouteFollower


class AStarPolicy:
    """Policy protocol of socialwm.eval.policy; reads info["robot_pose"], info["route"] and
    info["goal"], never the camera nor the humans."""

    name = "astar"
    needs_rgb = False

    def __init__(self, robot_cfg, **follower_kwargs):
        self.follower = RouteFollower(robot_cfg, **follower_kwargs)

    def reset(self, ctx=None) -> None:
        self.follower.reset()

    def act(self, obs, info) -> np.ndarray:
        """(fwd_m, lat_m, yaw_rad) float32; obs is not used."""
        return self.follower.act(info)
