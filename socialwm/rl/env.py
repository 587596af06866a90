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
    return np.array(_pointgoal_f(robot_pose, goal_xy, scale_m), np.float32)


def _pointgoal_f(robot_pose, goal_xy, scale_m: float) -> tuple[float, float, float]:
    """pointgoal as Python floats (before the float32 rounding)."""
    x, y, yaw = float(robot_pose[0]), float(robot_pose[1]), float(robot_pose[2])
    dx, dy = float(goal_xy[0]) - x, float(goal_xy[1]) - y
    bearing = math.atan2(dy, dx) - yaw
    return math.hypot(dx, dy) / scale_m, math.cos(bearing), math.sin(bearing)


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
        out = np.empty(self.k * self.r + 4, np.float32)
        self.write(out, robot_pose, goal_xy)
        return out

    def write(self, out: np.ndarray, robot_pose, goal_xy) -> None:
        """Write vector(robot_pose, goal_xy) into out (D,) float32 (a row of the lockstep envs' observations)."""
        kr = self.k * self.r
        out[:kr] = self.stack.reshape(-1)
        out[kr:kr + 3] = _pointgoal_f(robot_pose, goal_xy, self.scale)
        out[kr + 3] = self.prev + 1


def privileged(core: SocialNavCore, n_max: int, n_future: int) -> dict:
    """The humans' state in the robot frame (training targets only): count (min(N, n_max)), pos (n_max, 2) of
    the nearest n_max, mask (n_max,), future (n_max, n_future, 2) their next path points, and for the reward
    dists (N,) all centre distances and path_hit (N,) the index of the first of each human's next
    FUTURE_PENALTY_POINTS path points within 0.05 m of the robot (-1: none). `privileged_batch` for one core."""
    return privileged_batch([sim_state(core)], n_max, n_future)[0]


def sim_state(core: SocialNavCore) -> tuple:
    """What `privileged_batch` reads of a core: (robot pose [x, y, yaw], humans (N, 2), crowd). It stays valid
    after the core's next reset (which builds a new crowd and humans array and moves the pose: the pose is
    copied), so an ended episode's last state can be scored beside the next episode's first."""
    return core.physics.pose.tolist(), core.humans, core.crowd


def _path_points(starts: np.ndarray, routes: list, first: list, steps_m: np.ndarray, n_points: int) -> np.ndarray:
    """(N, n_points, 2): the points 1..n_points x steps_m[i] of arc along polyline [starts[i], *routes[i][first[i]:]]
    (each human's path over its next steps: its route (K_i, 2) from its next waypoint on), its end point where the
    polyline is shorter. The polylines are padded to one length with their end point (zero-length segments), so
    all N are one set of numpy calls."""
    n = len(starts)
    lens = np.fromiter(map(len, routes), np.int64, n)
    rem = np.maximum(lens - np.asarray(first, np.int64).reshape(n), 0)       # route points ahead of each human
    width = max(2, int(rem.max()) + 1)
    col = np.minimum(np.arange(width), rem[:, None])          # polyline point j (its end point past the end)
    # rows of [starts, *routes]: point 0 is the human's position, point j > 0 its route's point first + j - 1
    row = np.where(col == 0, np.arange(n)[:, None], (n - 1 + np.cumsum(lens) - rem)[:, None] + col)
    poly = np.concatenate([starts, *routes])[row]             # (N, width, 2)
    seg = poly[:, 1:] - poly[:, :-1]                          # (N, S, 2)
    length = np.hypot(seg[..., 0], seg[..., 1])               # (N, S)
    end_arc = np.cumsum(length, axis=1)
    arc = steps_m[:, None] * np.arange(1, n_points + 1)       # (N, P)
    k = (end_arc[:, None, :] < arc[:, :, None]).sum(axis=2)   # the segment each point is on (S: beyond the end)
    on = np.minimum(k, width - 2) + (width - 1) * np.arange(n)[:, None]   # that segment of the N x S, flat
    seg_len = length.ravel()[on]
    frac = np.divide(arc - (end_arc.ravel()[on] - seg_len), seg_len, out=np.zeros_like(arc), where=seg_len > 0)
    pts = poly[:, :-1].reshape(-1, 2)[on] + seg.reshape(-1, 2)[on] * frac[..., None]
    return np.where((k >= width - 1)[..., None], poly[:, -1:], pts)   # beyond the end: the end point


def privileged_batch(states: list, n_max: int, n_future: int) -> list[dict]:
    """`privileged` of every state (`sim_state` of the lockstep training envs), in one set of numpy calls over
    all their humans. A human's next path points are FUTURE_PENALTY_POINTS (or n_future, if more) points its per-step
    distance apart along its remaining route; path_hit tests the first FUTURE_PENALTY_POINTS of them."""
    n_env = len(states)
    poses = [st[0] for st in states]
    xy = np.array([p[:2] for p in poses], np.float64).reshape(n_env, 2)
    cs = np.array([(math.cos(p[2]), math.sin(p[2])) for p in poses], np.float64).reshape(n_env, 2)
    counts = [len(st[1]) for st in states]
    pos = np.zeros((n_env, n_max, 2), np.float32)
    fut = np.zeros((n_env, n_max, n_future, 2), np.float32)
    mask = np.zeros((n_env, n_max), np.float32)
    owner = np.repeat(np.arange(n_env), counts)
    total = len(owner)
    dists = np.zeros(0)
    path_hit = np.full(0, -1, np.int64)
    if total:
        hum = np.concatenate([np.asarray(st[1], np.float64).reshape(-1, 2) for st in states])
        at = xy[owner]                                        # each human's robot
        rel = hum - at
        dists = np.hypot(rel[:, 0], rel[:, 1])
        routes, first, steps_m = [], [], []
        for _, _, crowd in states:
            routes += crowd.routes
            first += crowd.wp_index
            step_s = crowd.step_s
            steps_m += [sp * step_s for sp in crowd._speed]
        pts = _path_points(hum, routes, first, np.array(steps_m, np.float64), max(n_future, FUTURE_PENALTY_POINTS))
        near = pts[:, :FUTURE_PENALTY_POINTS] - at[:, None]
        on_path = np.hypot(near[..., 0], near[..., 1]) <= 0.05
        path_hit = np.where(on_path.any(axis=1), on_path.argmax(axis=1), -1).astype(np.int64)
        # the nearest n_max of each core's humans (stable order among equal distances), in its robot's frame
        # (owner is sorted, so the sorted order keeps each core's block in place: owner[order] is owner)
        order = np.lexsort((dists, owner))
        rank = np.arange(total) - (np.cumsum(counts) - counts)[owner]
        h, e, slot = order, owner, rank
        if max(counts) > n_max:
            keep = rank < n_max
            h, e, slot = order[keep], owner[keep], rank[keep]
        cs_e = cs[e]
        c, s = cs_e[:, :1], cs_e[:, 1:]
        r = pts[h, :n_future] - xy[e][:, None]
        fut[e, slot, :, 0] = r[..., 0] * c + r[..., 1] * s
        fut[e, slot, :, 1] = -r[..., 0] * s + r[..., 1] * c
        rh = rel[h]
        pos[e, slot, 0] = rh[:, 0] * c[:, 0] + rh[:, 1] * s[:, 0]
        pos[e, slot, 1] = -rh[:, 0] * s[:, 0] + rh[:, 1] * c[:, 0]
        mask[e, slot] = 1.0
    out, lo = [], 0
    for m, p_i, m_i, f_i in zip(counts, pos, mask, fut):
        out.append({"count": min(m, n_max), "pos": p_i, "mask": m_i, "future": f_i,
                    "dists": dists[lo:lo + m], "path_hit": path_hit[lo:lo + m]})
        lo += m
    return out


def training_sim_config(sim_cfg: SimConfig, scenes: int) -> SimConfig:
    """The env config of the home family's training split with `scenes` scenes."""
    return dataclasses.replace(sim_cfg, family="home", split="train", n_scenes=scenes)


class TrainEnv:
    """n in-process envs stepped in lockstep, auto-reset.

    step(actions, reward_fn) -> (obs (n, D), rewards (n,), done (n,) bool, truncated (n,) bool, final_obs {env:
    obs of the last frame, truncated episodes only}, finished [episode stats]); reward_fn gets each env's
    socialwm.rl.rewards.StepEvent, and `priv` holds each env's privileged targets (`privileged`) at its
    current observation when `need_privileged`. Bit for bit the same as stepping each env on its own."""

    def __init__(self, sim_cfg: SimConfig, cfg: RLConfig, n: int, scenes: int, seed: int,
                 need_privileged: bool = False):
        self.sim_cfg = sim_cfg = training_sim_config(sim_cfg, scenes)
        self.cfg, self.n, self.scenes = cfg, n, scenes
        self.need_privileged = need_privileged
        self.table = action_table(sim_cfg.robot)
        self._commands = [tuple(row) for row in self.table.tolist()]      # the table's rows as float tuples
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
        envs = list(range(self.n))
        self._start(envs)
        cores = self.cores
        scans = self.sensor.scan_batch([c.scene.walls for c in cores], [c.physics.pose for c in cores],
                                       [c.humans for c in cores])
        self.priv = self._privileged([sim_state(c) for c in cores])
        self.obs = np.stack([self._first_obs(i, scans[i]) for i in envs])
        return self.obs

    def _start(self, envs) -> None:
        for i in envs:
            rng = self.rngs[i]
            self.cores[i].reset(rng, scene_index=int(rng.integers(self.scenes)))

    def _first_obs(self, i: int, scan: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Env i's first observation of an episode (written into `out` if given)."""
        core = self.cores[i]
        self.last_scan[i] = scan
        self.builders[i].reset(scan)
        self.ep_return[i], self.ep_len[i] = 0.0, 0
        if out is None:
            return self.builders[i].vector(core.physics.pose, core.goal)
        self.builders[i].write(out, core.physics.pose, core.goal)
        return out

    def _privileged(self, states) -> list:
        if not self.need_privileged:
            return [None] * len(states)
        return privileged_batch(states, self.cfg.aux_humans, self.cfg.aux_future_points)

    def step(self, actions, reward_fn):
        """Advance every env by its action index; reward_fn(StepEvent) -> float. Every env steps and the envs
        whose episode ended start the next; then one privileged-target pass (each env's current state, and the
        ended episodes' last states for their rewards) and one ray cast (each env's current view, and the
        truncated episodes' last views for their final observations) see them all."""
        from socialwm.rl.rewards import StepEvent

        n, cores = self.n, self.cores
        done = np.zeros(n, bool)
        truncated = np.zeros(n, bool)
        final_obs, finished = {}, []
        actions = np.asarray(actions).tolist()
        commands = self._commands
        events, ended, last = [], [], {}
        for i, a in enumerate(actions):
            core = cores[i]
            geo0 = core.geodesic
            goal_dist, success, collision, contact, term, trunc = core.step_outcome(commands[a])
            events.append((geo0, core.geodesic, success, collision, contact, goal_dist))
            if term or trunc:
                done[i], truncated[i] = True, bool(trunc and not term)
                ended.append(i)
                # the episode's last state, kept through the reset: its reward's humans, its final view
                last[i] = (sim_state(core), core.scene.walls, core.goal)
        self._start(ended)
        states = [sim_state(c) for c in cores]
        privs = self._privileged(states + [last[i][0] for i in ended])
        self.priv = privs[:n]
        step_priv = privs[:n]
        for j, i in enumerate(ended):
            step_priv[i] = privs[n + j]
        cut = [i for i in ended if truncated[i]]
        scans = self.sensor.scan_batch([c.scene.walls for c in cores] + [last[i][1] for i in cut],
                                       [st[0] for st in states] + [last[i][0][0] for i in cut],
                                       [c.humans for c in cores] + [last[i][0][1] for i in cut])
        r = [float(reward_fn(StepEvent(*ev) if priv is None else StepEvent(*ev, priv["dists"], priv["path_hit"])))
             for ev, priv in zip(events, step_priv)]
        rewards = np.array(r, np.float32)
        self.ep_return += r
        self.ep_len += 1
        obs = np.empty_like(self.obs)
        for j, i in enumerate(cut):
            b = self.builders[i]
            b.push(scans[n + j], actions[i])
            final_obs[i] = b.vector(last[i][0][0], last[i][2])
        self.last_scan[:] = scans[:n]                 # (the ended envs' rows again in _first_obs: the same scans)
        for i, b in enumerate(self.builders):
            if i in last:
                finished.append({"return": float(self.ep_return[i]), "length": int(self.ep_len[i]),
                                 "success": events[i][2],
                                 "collision": events[i][3] and not truncated[i],
                                 "timeout": bool(truncated[i])})
                self._first_obs(i, scans[i], obs[i])
            else:
                b.push(scans[i], actions[i])
                b.write(obs[i], cores[i].physics.pose, cores[i].goal)
        self.obs = obs
        return obs, rewards, done, truncated, final_obs, finished
