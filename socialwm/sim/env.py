"""SocialNav-v0: the Gymnasium environment (docs/simulator.md).

Step order: humans move first (seeing the robot at x_t); then, in collect mode, the keep-out
gate cuts the command's translation to the largest safe fraction; the robot moves in pymunk
(sliding on walls), yaw always executes fully; then the camera renders x_{t+1}.

reward = geodesic_to_goal(x_t) - geodesic_to_goal(x_{t+1}) - collision_penalty * collision.
terminated: success (centre within success_radius_m of the goal), or a human collision in
eval mode; truncated at max_steps.
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from socialwm.sim import geodesic as G
from socialwm.sim.config import SimConfig, max_humans
from socialwm.sim.humans import Crowd, orca_simulator, spawn_humans
from socialwm.sim.robot import RobotPhysics, body_frame_f
from socialwm.sim.scene import make_scene, scene_appearance

MODES = ("collect", "eval")
XY_LIMIT_M = 1000.0
_PI32 = np.float32(np.pi)


def gate_fraction_xy(x: float, y: float, dx: float, dy: float, humans, gate_m: float) -> float:
    """gate_fraction with Python floats; humans an iterable of (x, y) pairs."""
    dd = dx * dx + dy * dy
    if dd <= 0.0:
        return 1.0
    g2 = gate_m * gate_m
    best = 1.0
    for hx, hy in humans:
        wx = x - hx
        wy = y - hy
        wd = wx * dx + wy * dy
        if wd >= 0:                              # not approaching: no limit
            continue
        ww = wx * wx + wy * wy
        if ww < g2:                              # inside and approaching: no translation
            return 0.0
        disc = wd * wd - dd * (ww - g2)
        if disc > 0:
            t1 = (-wd - math.sqrt(disc)) / dd
            if t1 < 1.0:
                s = min(max(t1 - 1e-7, 0.0), 1.0)
                if s < best:
                    best = s
    return best


def gate_fraction(p0: np.ndarray, d: np.ndarray, humans: np.ndarray, gate_m: float) -> float:
    """Largest s in [0,1] such that along p0 + t*d, t in [0,s], no human at `humans` (N,2)
    gets closer than gate_m, and no human already closer than gate_m gets any closer."""
    h = np.asarray(humans, np.float64).reshape(-1, 2).tolist()
    return gate_fraction_xy(float(p0[0]), float(p0[1]), float(d[0]), float(d[1]), h,
                            float(gate_m))


def gate_violated_xy(x0, y0, x1, y1, humans, gate_m, tol=1e-7) -> bool:
    """gate_violated with Python floats; humans an iterable of (x, y) pairs."""
    for hx, hy in humans:
        d0 = math.hypot(hx - x0, hy - y0)
        d1 = math.hypot(hx - x1, hy - y1)
        if d1 < min(gate_m, d0) - tol:
            return True
    return False


def gate_violated(p0, p1, humans, gate_m, tol=1e-7) -> bool:
    """True when the move p0 -> p1 ends closer than min(gate_m, previous distance) to a human."""
    h = np.asarray(humans, np.float64).reshape(-1, 2).tolist()
    return gate_violated_xy(float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]), h,
                            float(gate_m), tol)


ACTION_FIELDS = ("fwd_m", "lat_m", "yaw_rad")


def check_action(action) -> tuple[float, float, float]:
    """(fwd_m, lat_m, yaw_rad) as Python floats; ValueError naming the field when the action is
    not 3 finite numbers."""
    if type(action) is tuple and len(action) == 3 and all(type(v) is float for v in action):
        values = action                         # the training envs' action table: no array round trip
    else:
        try:
            arr = np.asarray(action, np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action: expected 3 numbers {ACTION_FIELDS}, got {action!r} ({err})") from None
        if arr.size != 3:
            raise ValueError(f"action: expected 3 numbers {ACTION_FIELDS}, got shape {arr.shape}")
        values = arr.reshape(3).tolist()
    for name, v in zip(ACTION_FIELDS, values):
        if not math.isfinite(v):
            raise ValueError(f"action {name}: {v} is not finite")
    return tuple(values)


def _check_numbers(field: str, value, n: int | None) -> None:
    try:
        arr = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"episode spec '{field}': expected numbers, got {value!r}") from None
    if n is not None and arr.shape != (n,):
        raise ValueError(f"episode spec '{field}': expected {n} numbers, got shape {arr.shape}")
    if arr.size and not np.isfinite(arr).all():
        raise ValueError(f"episode spec '{field}': values must be finite, got {value!r}")


def _check_index(field: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
        raise ValueError(f"{field}: expected an integer >= 0, got {value!r}")


def check_episode_spec(spec, cfg: SimConfig) -> None:
    """ValueError naming the field when `spec` is not a replayable episode of `cfg`'s family and
    split (the dict `episode_spec()` returns)."""
    if not isinstance(spec, dict):
        raise ValueError(f"episode spec: expected a dict from episode_spec(), got {type(spec).__name__}")
    for key in ("scene_index", "seed", "start", "goal", "humans"):
        if key not in spec:
            raise ValueError(f"episode spec lacks '{key}' (keys: {sorted(spec)})")
    for key in ("family", "split"):
        if spec.get(key, getattr(cfg, key)) != getattr(cfg, key):
            raise ValueError(f"episode spec '{key}' is {spec[key]!r} but the env's is {getattr(cfg, key)!r}")
    for key in ("scene_index", "seed"):
        _check_index(f"episode spec '{key}'", spec[key])
    _check_numbers("start", spec["start"], 3)
    _check_numbers("goal", spec["goal"], 2)
    if not isinstance(spec["humans"], list):
        raise ValueError(f"episode spec 'humans': expected a list, got {type(spec['humans']).__name__}")
    for i, h in enumerate(spec["humans"]):
        where = f"humans[{i}]"
        if not isinstance(h, dict):
            raise ValueError(f"episode spec '{where}': expected a dict, got {type(h).__name__}")
        for key, n in (("start", 2), ("speed_m_per_step", None), ("rgb", 3)):
            if key not in h:
                raise ValueError(f"episode spec '{where}' lacks '{key}'")
            _check_numbers(f"{where}.{key}", h[key], n)
        if np.ndim(h["speed_m_per_step"]) != 0 or h["speed_m_per_step"] < 0:
            raise ValueError(f"episode spec '{where}.speed_m_per_step': expected a number >= 0")
        if "waypoints" not in h:
            raise ValueError(f"episode spec '{where}' lacks 'waypoints'")
        _check_numbers(f"{where}.waypoints", h["waypoints"], None)
        if np.size(h["waypoints"]) % 2:
            raise ValueError(f"episode spec '{where}.waypoints': expected (x, y) pairs")


GOAL_FIELDS_KEPT = 64         # goal distance fields a core keeps (fixed episodes revisit their goals)


class SocialNavCore:
    """Simulator without rendering or Gymnasium plumbing."""

    def __init__(self, cfg: SimConfig, mode: str = "collect"):
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.cfg, self.mode = cfg, mode
        self._physics = {}             # scene_id -> RobotPhysics
        self._goal_fields = {}         # (scene_id, goal) -> Field, the last GOAL_FIELDS_KEPT (_keep_field)
        self._rvo = {}                 # pedestrians' ORCA simulators, reused across episodes (Crowd)
        self.scene = None

    # ----------------------------------------------------------------- reset
    def _keep_field(self, key: tuple, field: G.Field) -> None:
        """Cache a goal's distance field, dropping the oldest beyond GOAL_FIELDS_KEPT (a field is ~64 KB: a
        training env starts tens of thousands of episodes, each with a fresh goal)."""
        fields = self._goal_fields
        fields[key] = field
        while len(fields) > GOAL_FIELDS_KEPT:
            del fields[next(iter(fields))]

    def reset(self, rng: np.random.Generator, scene_index=None, episode=None) -> dict:
        cfg, rc = self.cfg, self.cfg.robot
        res = cfg.grid_res_m
        fresh = None
        if episode is not None:
            check_episode_spec(episode, cfg)           # before any state changes
            scene_index = int(episode["scene_index"])
        elif scene_index is not None:
            _check_index("scene_index", scene_index)
        else:
            scene_index = int(rng.integers(cfg.n_scenes))
        self.scene = scene = make_scene(cfg.family, cfg.split, int(scene_index), cfg.appearance)
        grid = G.get_grid(scene, rc.radius_m, res)
        if episode is None:
            ep_seed = int(rng.integers(2**31 - 1))
            erng = np.random.default_rng(ep_seed)
            start, goal, field = G.sample_start_goal(
                grid, erng, cfg.episode.geodesic_min_m, cfg.episode.geodesic_max_m,
                min_clearance_m=rc.radius_m + 0.1)
            self._keep_field((scene.scene_id, tuple(goal)), field)
            start_pose = np.array([start[0], start[1], erng.uniform(-np.pi, np.pi)])
            route, route_len = G.route(field, start)
            fresh = (field, route, route_len)        # the episode's route, reused below
            n_h = int(erng.integers(cfg.humans.min_count, max_humans(cfg) + 1))
            humans = spawn_humans(scene, cfg.humans, res, erng, n_h, start_pose, route,
                                  speed_ratio=rc.fwd_max_m / 0.25)
            episode = {"family": cfg.family, "split": cfg.split, "scene_index": int(scene_index),
                       "scene_id": scene.scene_id, "seed": ep_seed,
                       "start": start_pose.tolist(), "goal": [float(goal[0]), float(goal[1])],
                       "humans": humans}
        else:
            goal = np.asarray(episode["goal"], np.float64)
            start_pose = np.asarray(episode["start"], np.float64)
        self._spec = episode
        key = (scene.scene_id, tuple(np.asarray(episode["goal"], np.float64)))
        if key not in self._goal_fields:
            self._keep_field(key, G.distance_field(grid, np.asarray(episode["goal"])))
        self.field = self._goal_fields[key]
        self.goal = np.asarray(episode["goal"], np.float64)
        self._goal_xy = (float(self.goal[0]), float(self.goal[1]))
        if fresh is not None and fresh[0] is self.field:
            self.route, self.route_length_m = fresh[1], fresh[2]
        else:
            self.route, self.route_length_m = G.route(self.field, start_pose[:2])
        if scene.scene_id not in self._physics:
            if len(self._physics) > 32:
                self._physics.clear()
            self._physics[scene.scene_id] = RobotPhysics(scene.walls, rc.radius_m, rc.step_s,
                                                         rc.physics_substeps, grid,
                                                         G.get_wall_probe(scene, res))
        self.physics = self._physics[scene.scene_id]
        self.physics.reset(start_pose)
        self.crowd = Crowd(scene, cfg.humans, res, rc.step_s, rc.radius_m, episode["humans"],
                           np.random.default_rng([int(episode["seed"]), 1]), sims=self._rvo)
        self.humans = self.crowd.pos.copy()
        self.robot_vel = (0.0, 0.0)
        self.steps = 0
        self.geodesic = self.field.distance(start_pose[:2])
        self.done = False
        return self._info(np.zeros(3), np.zeros(3), False, False, False, 1.0,
                          self._min_human_dist(*self.physics.pose[:2].tolist()))

    def episode_spec(self) -> dict:
        return self._spec

    def warm_crowds(self) -> None:
        """Build the current scene's pedestrian ORCA simulators for every human count an episode can have
        (each is otherwise built by this core's first episode with that count in the scene)."""
        for n in range(max_humans(self.cfg) + 1):
            orca_simulator(self.scene, self.cfg.humans, self.cfg.robot.step_s, n, self._rvo)

    # ------------------------------------------------------------------ step
    def _min_human_dist(self, x: float, y: float, humans: list | None = None) -> float:
        """Distance from (x, y) to the nearest human (humans: their positions as a list, default self.humans)."""
        return min((math.hypot(hx - x, hy - y) for hx, hy in (self.humans.tolist() if humans is None else humans)),
                   default=float("inf"))

    def step(self, action) -> tuple[dict, float, bool, bool]:
        cfg = self.cfg
        a0, a1, a2 = check_action(action)              # before any state changes
        if self.scene is None:
            raise RuntimeError("step() before reset()")
        geo0 = self.geodesic
        nominal, realized, blocked, collision, contact, frac, hd, _, success = self._advance(a0, a1, a2)
        reward = float(geo0 - self.geodesic) - cfg.episode.collision_penalty * collision
        if not math.isfinite(reward):
            reward = -cfg.episode.collision_penalty * collision
        terminated, truncated = self._ends(success, collision)
        info = self._info(nominal, realized, blocked, collision, contact, frac, hd)
        info["success"] = success
        return info, reward, terminated, truncated

    def step_outcome(self, command: tuple[float, float, float]) -> tuple[float, bool, bool, bool, bool, bool]:
        """step() for the training envs (socialwm.rl.env.TrainEnv), without its info dict and reward: `command`
        a (fwd_m, lat_m, yaw_rad) tuple of finite Python floats (a row of their action table, checked once).
        The state moves exactly as step() moves it. Returns (straight-line distance to the goal after the step,
        success, collision, wall_contact, terminated, truncated); the geodesic distance is self.geodesic."""
        if self.scene is None:
            raise RuntimeError("step() before reset()")
        _, _, _, collision, contact, _, _, goal_dist, success = self._advance(*command)
        return (goal_dist, success, collision, bool(contact)) + self._ends(success, collision)

    def _ends(self, success: bool, collision: bool) -> tuple[bool, bool]:
        """(terminated, truncated) after a step: success, or a human collision in eval mode; max_steps."""
        terminated = success or (collision and self.mode == "eval")
        return bool(terminated), bool((not terminated) and self.steps >= self.cfg.episode.max_steps)

    def _advance(self, a0: float, a1: float, a2: float) -> tuple:
        """One step of the checked action (a0, a1, a2): humans, keep-out gate, robot, geodesic distance.
        Returns (nominal (clipped) action, realized action, blocked, collision, wall contact, gate fraction,
        nearest human's distance, straight-line goal distance, success)."""
        cfg, rc = self.cfg, self.cfg.robot
        lo, hi = rc.action_low, rc.action_high
        a0, a1, a2 = min(max(a0, lo[0]), hi[0]), min(max(a1, lo[1]), hi[1]), min(max(a2, lo[2]), hi[2])
        physics = self.physics
        x0, y0, th0 = physics.pose.tolist()
        self.humans = self.crowd.step((x0, y0), self.robot_vel)
        hum = self.humans.tolist()
        c, s = math.cos(th0), math.sin(th0)
        dx, dy = c * a0 - s * a1, s * a0 + c * a1
        moving = dx * dx + dy * dy > 1e-18
        frac = 1.0
        gate_m = cfg.gate.distance_m
        collect = self.mode == "collect"
        if collect and moving:
            frac = gate_fraction_xy(x0, y0, dx, dy, hum, gate_m)
        if frac > 0:
            pose1, contact = physics.move_xy(frac * dx, frac * dy, a2)
        else:
            pose1, contact = physics.move_xy(0.0, 0.0, a2)
        if collect and frac > 0 and gate_violated_xy(x0, y0, pose1[0], pose1[1], hum, gate_m):
            lo, hi = 0.0, frac                      # wall sliding deflected into the gate
            pose0 = np.array([x0, y0, th0])
            best = (np.array([x0, y0, pose1[2]]), False)
            for _ in range(10):
                mid = 0.5 * (lo + hi)
                physics.set_pose(pose0)
                p, cont = physics.move_xy(mid * dx, mid * dy, a2)
                if gate_violated_xy(x0, y0, p[0], p[1], hum, gate_m):
                    hi = mid
                else:
                    lo, best = mid, (p, cont)
            frac = lo
            pose1, contact = best                   # keep the accepted simulation result
            physics.set_pose(pose1)
        x1, y1, th1 = pose1.tolist()
        blocked = bool(moving and frac < 1 - 1e-6)
        realized = body_frame_f(x0, y0, th0, x1, y1, th1)
        self.robot_vel = ((x1 - x0) / rc.step_s, (y1 - y0) / rc.step_s)
        self.steps += 1
        self.geodesic = self.field.distance((x1, y1))
        hd = self._min_human_dist(x1, y1, hum)
        collision = bool(hd < cfg.episode.collision_dist_m)
        goal_dist = math.hypot(x1 - self._goal_xy[0], y1 - self._goal_xy[1])
        success = bool(goal_dist <= cfg.episode.success_radius_m)
        return (a0, a1, a2), realized, blocked, collision, contact, frac, hd, goal_dist, success

    def _info(self, nominal, realized, blocked, collision, contact, frac, min_hd) -> dict:
        return {
            "robot_pose": self.physics.pose.copy(),
            "humans": self.humans.copy(),
            "goal": self.goal.copy(),
            "geodesic_to_goal": float(self.geodesic),
            "realized_action": np.array(realized, np.float64),
            "nominal_action": np.array(nominal, np.float64),
            "gate_fraction": float(frac),
            "blocked": bool(blocked),
            "collision": bool(collision),
            "wall_contact": bool(contact),
            "min_human_dist": float(min_hd),
            "route": self.route.copy(),
            "route_length_m": float(self.route_length_m),
            "scene_id": self.scene.scene_id,
            "step": int(self.steps),
            "success": False,
        }


class SocialNavEnv(gym.Env):
    """Gymnasium env. obs: rgb (H,W,3) uint8, pose (3,) float32 x,y,yaw, goal (2,) float32.
    action: (fwd_m, lat_m, yaw_rad) body-frame displacement per step, clipped to bounds.
    reset options: scene_index (int) or episode (a dict from episode_spec(), replayed exactly).
    render_obs=False skips the camera (obs rgb is zeros; for calibration / fast rollouts)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(self, cfg: SimConfig | None = None, mode: str = "collect",
                 render_mode: str | None = None, render_obs: bool = True):
        self.cfg = cfg = cfg if cfg is not None else SimConfig()
        self.mode = mode
        self.core = SocialNavCore(cfg, mode)
        self.render_mode = render_mode
        self.render_obs = render_obs
        cam, rc = cfg.camera, cfg.robot
        self.observation_space = spaces.Dict({
            "rgb": spaces.Box(0, 255, (cam.height, cam.width, 3), np.uint8),
            "pose": spaces.Box(np.array([-XY_LIMIT_M, -XY_LIMIT_M, -np.pi], np.float32),
                               np.array([XY_LIMIT_M, XY_LIMIT_M, np.pi], np.float32),
                               dtype=np.float32),
            "goal": spaces.Box(-XY_LIMIT_M, XY_LIMIT_M, (2,), np.float32),
        })
        self.action_space = spaces.Box(np.array(rc.action_low, np.float32), np.array(rc.action_high, np.float32),
                                       dtype=np.float32)
        self._renderer = None
        self._depth = np.zeros((cam.height, cam.width), np.float32)
        self._trail = []
        self._last_info = None

    @property
    def scene(self):
        return self.core.scene

    def episode_spec(self) -> dict:
        """JSON-serialisable spec of the current episode (pass as options={'episode': spec})."""
        return self.core.episode_spec()

    def render_depth(self) -> np.ndarray:
        """Depth image (H,W) float32 metres of the last observation."""
        return self._depth

    def _obs(self) -> dict:
        core = self.core
        pose = core.physics.pose
        cam = self.cfg.camera
        if self.render_obs:
            if self._renderer is None:
                from socialwm.sim.render import EgoRenderer
                self._renderer = EgoRenderer(cam)
            sc = core.scene
            rgb, depth = self._renderer.render(sc.walls, sc.wall_texture, sc.wall_rgb, pose,
                                               core.humans, core.crowd.rgb, sc.family,
                                               appearance=scene_appearance(sc))
            self._depth = np.asarray(depth, np.float32)
        else:
            rgb = np.zeros((cam.height, cam.width, 3), np.uint8)
        pose32 = pose.astype(np.float32)
        if not -_PI32 <= pose32[2] <= _PI32:
            pose32[2] = min(max(pose32[2], -_PI32), _PI32)
        return {"rgb": np.ascontiguousarray(rgb, np.uint8), "pose": pose32,
                "goal": core.goal.astype(np.float32)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        info = self.core.reset(self.np_random, options.get("scene_index"), options.get("episode"))
        self._trail = [info["robot_pose"][:2].copy()]
        self._last_info = info
        return self._obs(), info

    def step(self, action):
        info, reward, terminated, truncated = self.core.step(action)
        self._trail.append(info["robot_pose"][:2].copy())
        self._last_info = info
        return self._obs(), reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self.core.scene is None:
            return None
        from socialwm.sim.render import render_topdown
        core = self.core
        return render_topdown(core.scene.walls, core.physics.pose, core.humans, core.goal,
                              route=core.route, trail=np.asarray(self._trail),
                              bounds=core.scene.bounds)
