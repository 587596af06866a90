"""The ORCA baseline: the geodesic route plus reciprocal collision avoidance on privileged state.

Each step:
1. Preferred velocity: toward the route lookahead point of the A* controller (RouteFollower's
   never-backward progress and corner rule), at full speed v_max = fwd_max_m / step_s; once the
   lookahead reaches the route's end, toward the goal, slowing to arrive there in one step.
   Dodging can push the robot off the route (into a doorway, behind a wall corner); when it is
   more than `replan_dist_m` from the route, or a wall cuts the straight line to the lookahead
   point, the route is replanned from the robot's position on the scene's geodesic field (the
   map is as privileged as the humans here; at most once every `replan_every` steps).
2. ORCA (pyrvo, the RVO2 library): the robot is an agent of radius robot radius + `margin_m`,
   each human an agent of radius human radius at its privileged position `info["humans"]` with
   velocity = (positions now - positions at the previous step) / step_s (zero at the first step
   and whenever the human count changes). The humans' preferred velocity is their current one
   (they are assumed to keep walking); the robot's current velocity is its realized one. ORCA
   returns the robot's collision-free velocity v (world frame, m/s) over `time_horizon_s`.
   The scene's wall boxes are ORCA obstacles (horizon `time_horizon_obst_s`, off with
   `avoid_walls=False`): without them ORCA dodges into walls, where the robot cannot go
   (H-Coll 8.0% instead of 1.5% on 200 home test episodes).
3. Action: the body-frame displacement d = v * step_s of the current heading, scaled down
   uniformly (direction kept: slowing is what ORCA's constraints tolerate best) until it fits
   fwd in [fwd_min_m, fwd_max_m] and |lat| <= lat_max_m; yaw turns toward v's direction (toward
   the preferred direction when |v| < `min_speed_turn` m/s), bounded by yaw_max_rad.

With no human (or none within `neighbor_dist_m`) v equals the preferred velocity, so the robot
follows the route like A* (it also translates while it turns). A fresh pyrvo simulator is built
per episode (the agent count is fixed; walls make a per-step rebuild cost ~2 ms) and its agents
are re-placed every step; it is never emptied with `clear_agents()`, which leaves stale
neighbours. One act() costs about 0.2 ms (the first of an episode ~2 ms, a replan 2-10 ms).
Needs info keys robot_pose, humans, goal, route, scene_id ("<family>-<split>-<index>"), step.
"""
from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np
import pyrvo

from socialwm.baselines.route_follower import RouteFollower
from socialwm.sim import geodesic as G
from socialwm.sim.scene import scene_from_id as scene_of  # "<family>-<split>-<index>" -> Scene

_TWO_PI = 2 * math.pi


class ORCAPolicy:
    """Privileged ORCA (reads info["humans"]); the Policy protocol of socialwm.eval.policy.

    time_horizon_s: ORCA horizon against humans [s]; margin_m: added to the robot radius [m]
    (for humans and walls); neighbor_dist_m: humans farther away are ignored [m];
    lookahead_m: route lookahead [m]; replan_dist_m: off-route distance that triggers a replan [m];
    grid_res_m: resolution of the replanning grid (the sim's grid_res_m).
    Defaults measured on 200 home test episodes: SR 98.5%, H-Coll 1.5%, PSC 71.6%; a larger
    margin trades SR / SPL for personal space (margin_m=0.2: SR 97%, SPL 0.79, PSC 76.6%)."""

    name = "orca"
    needs_rgb = False

    def __init__(self, robot_cfg, human_cfg, time_horizon_s: float = 2.0, margin_m: float = 0.1,
                 neighbor_dist_m: float = 5.0, max_neighbors: int = 16,
                 lookahead_m: float = 0.6, min_speed_turn: float = 0.1,
                 avoid_walls: bool = True, time_horizon_obst_s: float = 0.5,
                 replan_dist_m: float = 0.5, replan_every: int = 4, grid_res_m: float = 0.1):
        self.rc, self.hc = robot_cfg, human_cfg
        self.time_horizon_s, self.margin_m = float(time_horizon_s), float(margin_m)
        self.neighbor_dist_m, self.max_neighbors = float(neighbor_dist_m), int(max_neighbors)
        self.min_speed_turn = float(min_speed_turn)
        self.avoid_walls, self.time_horizon_obst_s = bool(avoid_walls), float(time_horizon_obst_s)
        self.replan_dist_m, self.replan_every = float(replan_dist_m), int(replan_every)
        self.grid_res_m = float(grid_res_m)
        self.v_max = robot_cfg.fwd_max_m / robot_cfg.step_s
        self._route = RouteFollower(robot_cfg, lookahead_m=lookahead_m)
        self.reset(None)

    def reset(self, ctx=None) -> None:
        """ctx (EpisodeContext) is not needed: everything comes from the info dicts."""
        self._route.reset()
        self._sim, self._key = None, None      # simulator of this episode, (n humans, scene)
        self._prev_humans = self._prev_xy = None
        self._episode = None           # (scene_id, goal) of the episode being driven
        self._plan = None              # replanned route (K, 2), None: info["route"]
        self._field = None
        self._last_replan = -10**9
        self.n_replans = 0

    # ---------------------------------------------------------------- route
    def _replan(self, info, x: float, y: float) -> None:
        scene = scene_of(info["scene_id"])
        if self._field is None:
            grid = G.get_grid(scene, self.rc.radius_m, self.grid_res_m)
            self._field = G.distance_field(grid, np.asarray(info["goal"], np.float64))
        route, _ = G.route(self._field, np.array([x, y]))
        if len(route) >= 2:
            self._plan = route
            self.n_replans += 1

    def _lookahead(self, route, x: float, y: float) -> tuple[float, float, float, bool]:
        """Lookahead point (x, y) [m] on route, the robot's distance to the route [m] and
        whether the point is the route's end."""
        rf = self._route
        rf._prepare(route)
        if len(rf._route) < 2:
            gx, gy = rf._route[-1].tolist()
            return gx, gy, 0.0, True
        arc = rf._project((x, y))
        cum = rf._cum_l
        px, py = rf._point(arc)
        nxt = cum[bisect_right(cum, arc + rf.corner_m) if arc + rf.corner_m < cum[-1] else -1]
        s = min(arc + rf.lookahead_m, nxt)
        tx, ty = rf._point(s)
        return tx, ty, math.hypot(px - x, py - y), s >= cum[-1] - 1e-9

    def _target(self, info, x: float, y: float) -> tuple[float, float, bool]:
        """Lookahead point (x, y) [m] and whether it is the goal itself. Unlike RouteFollower
        there is no straight-to-goal rule in the last metre: the lookahead reaches the goal by
        itself, and a wall may separate the robot from a goal 1 m away."""
        key = (info["scene_id"], tuple(np.asarray(info["goal"], np.float64).tolist()))
        if int(info.get("step", 1)) == 0 or key != self._episode:
            self._episode, self._plan, self._field = key, None, None
            self._last_replan = -10**9
            self._route.reset()
        route = info["route"] if self._plan is None else self._plan
        tx, ty, off_m, end = self._lookahead(route, x, y)
        step = int(info.get("step", 0))
        if step - self._last_replan >= self.replan_every and (
                off_m > self.replan_dist_m or G.segments_cross(
                    np.array([[x, y]]), np.array([[tx, ty]]), scene_of(info["scene_id"]).walls)[0]):
            self._last_replan = step
            self._replan(info, x, y)
            if self._plan is not None:
                tx, ty, _, end = self._lookahead(self._plan, x, y)
        if end:
            tx, ty = float(info["goal"][0]), float(info["goal"][1])
        return tx, ty, end

    # ----------------------------------------------------------------- ORCA
    def _build(self, n: int, scene_id) -> None:
        """A fresh simulator: the scene's wall boxes (scene_id None: none), the robot (agent 0),
        n humans. Built once per episode (the obstacle tree costs ~2 ms)."""
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(self.rc.step_s)
        if scene_id is not None:
            for poly in scene_of(scene_id).polygons:
                sim.add_obstacle([tuple(map(float, v)) for v in poly])
            sim.process_obstacles()
        neigh = max(self.max_neighbors, n)
        sim.add_agent((0.0, 0.0), self.neighbor_dist_m, neigh, self.time_horizon_s,
                      self.time_horizon_obst_s, self.rc.radius_m + self.margin_m, self.v_max)
        for i in range(n):
            sim.add_agent((1e5 + 100.0 * i, 1e5), self.neighbor_dist_m, neigh, self.time_horizon_s,
                          self.time_horizon_obst_s, self.hc.radius_m, 10.0)
        self._sim, self._key = sim, (n, scene_id)

    def velocity(self, info) -> tuple[float, float, float, float]:
        """ORCA velocity (vx, vy) and the preferred one (px, py) [m/s, world] for this info
        (advances the policy's state: call once per step)."""
        pose = info["robot_pose"]
        x, y = float(pose[0]), float(pose[1])
        tx, ty, at_goal = self._target(info, x, y)
        dx, dy = tx - x, ty - y
        dn = math.hypot(dx, dy)
        speed = min(self.v_max, dn / self.rc.step_s) if at_goal else self.v_max
        px, py = (dx / dn * speed, dy / dn * speed) if dn > 1e-9 else (0.0, 0.0)
        humans = np.asarray(info["humans"], np.float64).reshape(-1, 2)
        n = len(humans)
        key = (n, info["scene_id"] if self.avoid_walls else None)
        if int(info.get("step", 1)) == 0 or key != self._key:
            self._prev_humans, self._prev_xy = None, None
        if key != self._key:
            self._build(*key)
        sim, dt = self._sim, self.rc.step_s
        if self._prev_xy is not None:
            rvx, rvy = (x - self._prev_xy[0]) / dt, (y - self._prev_xy[1]) / dt
        else:
            rvx, rvy = 0.0, 0.0
        hv = ((humans - self._prev_humans) / dt if self._prev_humans is not None
              else np.zeros_like(humans))
        r = 0
        sim.set_agent_position(r, (x, y))
        sim.set_agent_velocity(r, (rvx, rvy))
        sim.set_agent_pref_velocity(r, (px, py))
        for i, ((hx, hy), (vx, vy)) in enumerate(zip(humans.tolist(), hv.tolist())):
            sim.set_agent_position(r + 1 + i, (hx, hy))
            sim.set_agent_velocity(r + 1 + i, (vx, vy))
            sim.set_agent_pref_velocity(r + 1 + i, (vx, vy))
        sim.do_step()
        vx, vy = sim.get_agent_velocity(r).to_tuple()
        self._prev_humans, self._prev_xy = humans.copy(), (x, y)
        return vx, vy, px, py

    def act(self, obs, info) -> np.ndarray:
        """(fwd_m, lat_m, yaw_rad) float32 within the robot's bounds; obs is not used."""
        rc = self.rc
        vx, vy, px, py = self.velocity(info)
        yaw = float(info["robot_pose"][2])
        if math.hypot(vx, vy) >= self.min_speed_turn:
            heading = math.atan2(vy, vx)
        elif math.hypot(px, py) > 1e-9:
            heading = math.atan2(py, px)
        else:
            heading = yaw
        err = (heading - yaw + math.pi) % _TWO_PI - math.pi
        yaw_cmd = min(max(err, -rc.yaw_max_rad), rc.yaw_max_rad)
        c, s = math.cos(yaw), math.sin(yaw)
        fwd = (c * vx + s * vy) * rc.step_s
        lat = (-s * vx + c * vy) * rc.step_s
        scale = 1.0
        if fwd > rc.fwd_max_m:
            scale = rc.fwd_max_m / fwd
        elif fwd < rc.fwd_min_m:
            scale = rc.fwd_min_m / fwd
        if abs(lat) * scale > rc.lat_max_m:
            scale = rc.lat_max_m / abs(lat)
        return np.array([fwd * scale, lat * scale, yaw_cmd], np.float32)
