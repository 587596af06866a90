"""The learned baselines' sensor, observation, actions and in-process training envs (numpy only).

Observation (the same at training and test time, for every row): the last `frame_stack` depth scans, the
point goal and the previous action, flattened into one float32 vector by `ObsBuilder`:

    [scan_{t-K+1} .. scan_t (K x R, depth / depth_max_m in [0, 1]), goal (distance / depth_max_m, cos, sin of
     the bearing in the robot frame), previous action index + 1 (0 = none yet)]

The scan is one horizontal row of the depth camera (`socialwm.sim.render.depth_scan`): our walls are vertical
and our pedestrians cylinders taller than the camera, so that row carries what the released methods' depth
image carries here. Nothing in it names a human: pedestrians are only nearer depth.

Actions: Discrete(4) stop (stand still), forward by the robot's fwd_max_m, turn left / right by its yaw_max_rad,
each a (fwd, lat, yaw) command inside RobotConfig.action_low / action_high. "stop" does not end the episode: our
success is reaching the goal radius (docs/metrics.md), so standing still is waiting.

`TrainEnv` steps n SocialNavCore envs (mode 'eval': no keep-out gate, a human contact ends the episode) on the
home family's training scenes; the privileged targets of Falcon's auxiliary tasks and NavThinker's dynamics
model (`privileged`) come from the simulator's state and go to the losses only, never into an observation.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from socialwm.rl.config import RLConfig
from socialwm.sim.config import SimConfig
from socialwm.sim.env import SocialNavCore
from socialwm.sim.render import depth_scan, depth_scan_batch, ray_offsets

ACTIONS = ("stop", "forward", "turn_left", "turn_right")
FUTURE_PENALTY_POINTS = 5          # Falcon's path penalty looks 5 points ahead on each human's path


def action_table(robot) -> np.ndarray:
    """(4, 3) commands (fwd_m, lat_m, yaw_rad) of ACTIONS, clipped into the robot's action bounds."""
    table = np.array([[0.0, 0.0, 0.0], [robot.fwd_max_m, 0.0, 0.0], [0.0, 0.0, robot.yaw_max_rad],
                      [0.0, 0.0, -robot.yaw_max_rad]], np.float64)
    return np.clip(table, robot.action_low, robot.action_high)


def obs_dim(cfg: RLConfig) -> int:
    return cfg.frame_stack * cfg.depth_rays + 3 + 1


class DepthSensor:
    """The depth camera's horizontal row: depth_rays rays over hfov_deg, normalised by depth_max_m."""

    def __init__(self, cfg: RLConfig, hfov_deg: float, human_radius_m: float):
        self.xc = ray_offsets(cfg.depth_rays, hfov_deg)
        self.max_m = float(cfg.depth_max_m)
        self.human_radius_m = float(human_radius_m)

    def scan(self, walls, robot_pose, humans_xy) -> np.ndarray:
        """(R,) float32 in [0, 1]."""
        d = depth_scan(walls, robot_pose, humans_xy, self.xc, self.max_m, self.human_radius_m)
        return d * np.float32(1.0 / self.max_m)

    def scan_batch(self, walls_list, robot_poses, humans_list) -> np.ndarray:
        """(n, R): row i equals scan(walls_list[i], robot_poses[i], humans_list[i]) exactly, in one ray cast."""
        d = depth_scan_batch(walls_list, robot_poses, humans_list, self.xc, self.max_m, self.human_radius_m)
        return d * np.float32(1.0 / self.max_m)


def pointgoal(robot_pose, goal_xy, scale_m: float) -> np.ndarray:
    """(3,) distance / scale_m, cos and sin of the goal's bearing from the robot's heading."""
    x, y, yaw = float(robot_pose[0]), float(robot_pose[1]), float(robot_pose[2])
    dx, dy = float(goal_xy[0]) - x, float(goal_xy[1]) - y
    bearing = math.atan2(dy, dx) - yaw
    return np.array([math.hypot(dx, dy) / scale_m, math.cos(bearing), math.sin(bearing)], np.float32)


class ObsBuilder:
    """One episode's observation: the scan stack and the previous action (module docstring)."""

    def __init__(self, cfg: RLConfig):
        self.k, self.r, self.scale = cfg.frame_stack, cfg.depth_rays, cfg.depth_max_m
        self.stack = np.zeros((self.k, self.r), np.float32)
        self.prev = -1

    def reset(self, scan: np.ndarray) -> None:
        self.stack[:] = scan
        self.prev = -1

    def push(self, scan: np.ndarray, action: int) -> None:
        self.stack[:-1] = self.stack[1:]
        self.stack[-1] = scan
        self.prev = int(action)

    def vector(self, robot_pose, goal_xy) -> np.ndarray:
        return np.concatenate([self.stack.reshape(-1), pointgoal(robot_pose, goal_xy, self.scale),
                               np.array([self.prev + 1], np.float32)])


def privileged(core: SocialNavCore, n_max: int, n_future: int) -> dict:
    """The humans' state in the robot frame (training targets only): count (min(N, n_max)), pos (n_max, 2) of
    the nearest n_max, mask (n_max,), future (n_max, n_future, 2) their next path points, and for the reward
    dists (N,) all centre distances and path_hit (N,) the index of the first of each human's next
    FUTURE_PENALTY_POINTS path points within 0.05 m of the robot (-1: none)."""
    x, y, yaw = core.physics.pose.tolist()
    c, s = math.cos(yaw), math.sin(yaw)
    crowd, hum = core.crowd, core.humans
    n = len(hum)
    dists = np.hypot(hum[:, 0] - x, hum[:, 1] - y) if n else np.zeros(0)
    pos = np.zeros((n_max, 2), np.float32)
    fut = np.zeros((n_max, n_future, 2), np.float32)
    mask = np.zeros(n_max, np.float32)
    path_hit = np.full(n, -1, np.int64)
    if n == 0:
        return {"count": 0, "pos": pos, "mask": mask, "future": fut, "dists": dists, "path_hit": path_hit}
    hypot = math.hypot
    step_s, routes, wp_index, speed = crowd.step_s, crowd._routes, crowd.wp_index, crowd._speed
    flat = []
    for i, (hx, hy) in enumerate(hum.tolist()):
        # the human's next path points, step_m apart along its route (its path over its next steps); the
        # path penalty's FUTURE_PENALTY_POINTS only for a human near enough for one to come within 0.05 m
        route, k, step_m = routes[i], wp_index[i], speed[i] * step_s
        near = dists[i] <= FUTURE_PENALTY_POINTS * step_m + 0.05 + 1e-6
        want = max(n_future, FUTURE_PENALTY_POINTS) if near else n_future
        pts, px, py, left, last = [], hx, hy, step_m, len(route)
        while len(pts) < want:
            if k >= last:
                pts.append((px, py))
                continue
            tx, ty = route[k]
            seg = hypot(tx - px, ty - py)
            if seg >= left:
                px, py = px + (tx - px) * left / seg, py + (ty - py) * left / seg
                pts.append((px, py))
                left = step_m
            else:
                left -= seg
                px, py = tx, ty
                k += 1
        if near:
            for t in range(FUTURE_PENALTY_POINTS):
                if hypot(pts[t][0] - x, pts[t][1] - y) <= 0.05:
                    path_hit[i] = t
                    break
        for px, py in pts[:n_future]:
            flat += (px, py)
    order = np.argsort(dists, kind="stable")[:n_max]
    m = len(order)
    rel = np.array(flat, np.float64).reshape(n, n_future, 2)[order] - (x, y)   # (m, n_future, 2)
    fut[:m, :, 0] = rel[..., 0] * c + rel[..., 1] * s
    fut[:m, :, 1] = -rel[..., 0] * s + rel[..., 1] * c
    rh = hum[order] - (x, y)
    pos[:m, 0] = rh[:, 0] * c + rh[:, 1] * s
    pos[:m, 1] = -rh[:, 0] * s + rh[:, 1] * c
    mask[:m] = 1.0
    return {"count": min(n, n_max), "pos": pos, "mask": mask, "future": fut, "dists": dists, "path_hit": path_hit}


def training_sim_config(sim_cfg: SimConfig, scenes: int) -> SimConfig:
    """The env config of the home family's training split with `scenes` scenes."""
    return dataclasses.replace(sim_cfg, family="home", split="train", n_scenes=scenes)


class TrainEnv:
    """n in-process envs stepped in lockstep, auto-reset, with the rows' step events.

    step(actions) -> (obs (n, D), events, done (n,) bool, final_obs {env: obs of the last frame, truncated
    episodes only}, finished [episode stats]); each event holds what a reward function and the auxiliary
    targets need (socialwm.rl.rewards.StepEvent fields plus `priv` when `need_privileged`)."""

    def __init__(self, sim_cfg: SimConfig, cfg: RLConfig, n: int, scenes: int, seed: int,
                 need_privileged: bool = False):
        self.sim_cfg = sim_cfg = training_sim_config(sim_cfg, scenes)
        self.cfg, self.n, self.scenes = cfg, n, scenes
        self.need_privileged = need_privileged
        self.table = action_table(sim_cfg.robot)
        self.sensor = DepthSensor(cfg, sim_cfg.camera.hfov_deg, sim_cfg.humans.radius_m)
        self.cores = [SocialNavCore(sim_cfg, mode="eval") for _ in range(n)]
        self.rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(n)]
        self.builders = [ObsBuilder(cfg) for _ in range(n)]
        self.ep_return = np.zeros(n)
        self.ep_len = np.zeros(n, np.int64)
        self.last_scan = np.zeros((n, cfg.depth_rays), np.float32)
        self.priv = [None] * n
        self.reset_all()

    def reset_all(self) -> np.ndarray:
        """A fresh episode in every env (each from its own stream); the new observations (n, D)."""
        self.obs = np.stack([self._reset(i) for i in range(self.n)])
        return self.obs

    def _scan(self, i: int) -> np.ndarray:
        core = self.cores[i]
        s = self.sensor.scan(core.scene.walls, core.physics.pose, core.humans)
        self.last_scan[i] = s
        return s

    def _reset(self, i: int) -> np.ndarray:
        core, rng = self.cores[i], self.rngs[i]
        core.reset(rng, scene_index=int(rng.integers(self.scenes)))
        self.builders[i].reset(self._scan(i))
        self.ep_return[i], self.ep_len[i] = 0.0, 0
        self.priv[i] = self._privileged(i)
        return self.builders[i].vector(core.physics.pose, core.goal)

    def _privileged(self, i: int):
        if not self.need_privileged:
            return None
        return privileged(self.cores[i], self.cfg.aux_humans, self.cfg.aux_future_points)

    def step(self, actions, reward_fn):
        """Advance every env by its action index; reward_fn(StepEvent) -> float."""
        from socialwm.rl.rewards import StepEvent

        obs = np.empty_like(self.obs)
        rewards = np.zeros(self.n, np.float32)
        done = np.zeros(self.n, bool)
        truncated = np.zeros(self.n, bool)
        final_obs, finished = {}, []
        actions = np.asarray(actions).tolist()
        ends = []
        for i, a in enumerate(actions):              # every env steps, then one ray cast sees them all
            core = self.cores[i]
            geo0 = core.geodesic
            info, _, term, trunc = core.step(self.table[a])
            priv = self._privileged(i)
            self.priv[i] = priv
            goal_m = math.hypot(info["robot_pose"][0] - core.goal[0], info["robot_pose"][1] - core.goal[1])
            ev = StepEvent(geo_prev=geo0, geo_new=core.geodesic, success=bool(info["success"]),
                           collision=bool(info["collision"]), wall_contact=bool(info["wall_contact"]),
                           goal_dist=goal_m, human_dists=None if priv is None else priv["dists"],
                           path_hit=None if priv is None else priv["path_hit"])
            r = float(reward_fn(ev))
            rewards[i] = r
            self.ep_return[i] += r
            self.ep_len[i] += 1
            ends.append((term, trunc, info))
        cores = self.cores
        self.last_scan[:] = self.sensor.scan_batch([c.scene.walls for c in cores], [c.physics.pose for c in cores],
                                                   [c.humans for c in cores])
        for i, (a, (term, trunc, info)) in enumerate(zip(actions, ends)):
            core = cores[i]
            self.builders[i].push(self.last_scan[i], a)
            o = self.builders[i].vector(core.physics.pose, core.goal)
            if term or trunc:
                done[i], truncated[i] = True, bool(trunc and not term)
                finished.append({"return": float(self.ep_return[i]), "length": int(self.ep_len[i]),
                                 "success": bool(info["success"]),
                                 "collision": bool(info["collision"]) and bool(term),
                                 "timeout": bool(trunc and not term)})
                if truncated[i]:
                    final_obs[i] = o
                o = self._reset(i)
            obs[i] = o
        self.obs = obs
        return obs, rewards, done, truncated, final_obs, finished
