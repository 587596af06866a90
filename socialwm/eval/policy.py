"""The one interface every evaluated method implements, so one episode runner serves them all.

A policy is reset once per episode with an `EpisodeContext` (what the method may know before it
moves: the goal, the reference route, the topological memory) and then asked for one action per
step from the latest observation and info dict of `SocialNavEnv` (mode 'eval'). Privileged
baselines (ORCA) read human positions from `info`; Social-WM reads only `obs["rgb"]`, its pose
and the goal (or the goal image).

The runner steps B episodes in lockstep (`BatchPolicy`): `start(ctx)` returns an episode's state
and `act_batch` answers for the B episodes at once (Social-WM batches its models across them);
`PerEpisode` gives a per-episode Policy (A*, ORCA) that face, one copy of it per episode.
"""
from __future__ import annotations

import copy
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


class BatchPolicy(Protocol):
    """What the episode runner drives: B episodes in lockstep, each with its own state."""

    name: str
    needs_rgb: bool

    def start(self, ctx: EpisodeContext) -> Any:
        """A new episode's state."""
        ...

    def act_batch(self, states: list, obs: list[dict], infos: list[dict]) -> list[np.ndarray]:
        """One nominal action per episode, for episodes that step together (`Policy.act`'s arguments)."""
        ...

    def episode_log(self, state) -> dict:
        """The method's own per-episode log arrays (added to the episode's npz), possibly empty."""
        ...


class PerEpisode:
    """A Policy whose act is cheap and whose episode state lives in the object (A*, ORCA) as a
    BatchPolicy: each episode drives its own fresh copy of `policy`."""

    def __init__(self, policy: Policy):
        self.policy, self.name, self.needs_rgb = policy, policy.name, policy.needs_rgb

    def start(self, ctx: EpisodeContext) -> Policy:
        policy = copy.deepcopy(self.policy)
        policy.reset(ctx)
        return policy

    def act_batch(self, states: list, obs: list[dict], infos: list[dict]) -> list[np.ndarray]:
        return [p.act(o, i) for p, o, i in zip(states, obs, infos)]

    def episode_log(self, state) -> dict:
        return state.episode_log() if hasattr(state, "episode_log") else {}
