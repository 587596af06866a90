"""The one interface every evaluated method implements, so one episode runner serves them all.

A policy is reset once per episode with an `EpisodeContext` (what the method may know before it
moves: the goal, the reference route, the topological memory) and then asked for one action per
step from the latest observation and info dict of `SocialNavEnv` (mode 'eval'). Privileged
baselines (ORCA) read human positions from `info`; Social-WM reads only `obs["rgb"]`, its pose
and the goal (or the goal image).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from socialwm.eval.goals import GOALS  # noqa: F401  (the goal settings, socialwm.eval.goals)


@dataclass
class EpisodeContext:
    """What a method knows at the start of an episode.

    spec: the env's episode spec (scene, start, goal, humans; `SocialNavEnv.episode_spec()`);
    goal_setting: one of socialwm.eval.goals.GOALS; goal_xy: (2,) final goal [m]; route: (P, 2) reference route
    waypoints from start to goal [m] (the geodesic shortest path); memory: the topological memory
    along the route (socialwm.eval.topomap.TopologicalMemory), None when the goal setting needs none;
    goal_images: {"final": (H, W, 3) uint8, "nodes": (N, H, W, 3) uint8} for image goals, else {};
    nav_grid: the scene's occupancy graph for the robot's radius (socialwm.sim.geodesic.NavGrid) and
    goal_field: its geodesic distance field to the goal (Field): the map knowledge that A* and ORCA
    plan on, for methods that use the map (none of it says where humans are).
    """

    spec: dict
    goal_setting: str
    goal_xy: np.ndarray
    route: np.ndarray
    memory: Any = None
    goal_images: dict = field(default_factory=dict)
    nav_grid: Any = None
    goal_field: Any = None


class Policy(Protocol):
    """name: the method's lower-case name (metrics.json folder); needs_rgb: whether the env must
    render the camera for it (False lets privileged baselines skip the renderer)."""

    name: str
    needs_rgb: bool

    def reset(self, ctx: EpisodeContext) -> None:
        ...

    def act(self, obs: dict, info: dict) -> np.ndarray:
        """obs: the env observation (rgb (H, W, 3) uint8, pose (3,), goal (2,)); info: the env info
        dict of the last reset / step. Returns the nominal action (fwd_m, lat_m, yaw_rad)."""
        ...
