"""The A* baseline's controller: pure pursuit along the geodesic route, ignoring humans."""
from __future__ import annotations

import math
from bisect import bisect_left, bisect_right

import numpy as np

_TWO_PI = 2 * math.pi


class RouteFollower:
    """act(info) -> (fwd_m, lat_m, yaw_rad). Needs info["robot_pose"], info["route"] (K,2)
    and info["goal"]. Turns toward a lookahead point on the route, drives at full speed when
    aligned, slows and uses the lateral axis in the last metre, stops at the goal."""

    def __init__(self, robot_cfg, lookahead_m: float = 0.6, align_rad: float = 0.6,
                 stop_m: float = 0.05, corner_m: float = 0.15):
        self.rc = robot_cfg
        self.corner_m = corner_m
        self.lookahead_m, self.align_rad, self.stop_m = lookahead_m, align_rad, stop_m
        self.reset()

    def reset(self) -> None:
        self._route_id = None
        self._arc = 0.0

    def _prepare(self, route):
        route = np.asarray(route, np.float64).reshape(-1, 2)
        key = (len(route), float(route[0, 0]), float(route[0, 1]), float(route[-1, 0]))
        if key != self._route_id:
            self._route_id = key
            self._route = route
            seg = np.diff(route, axis=0)
            self._seg = seg
            self._seg_len = np.maximum(np.hypot(seg[:, 0], seg[:, 1]), 1e-9)
            self._cum = np.concatenate([[0.0], np.cumsum(self._seg_len)])
            self._arc = 0.0
            # Python-float copies for the per-step geometry (a handful of segments)
            self._segs = list(zip(route[:-1, 0].tolist(), route[:-1, 1].tolist(),
                                  seg[:, 0].tolist(), seg[:, 1].tolist(),
                                  self._seg_len.tolist(), self._cum[:-1].tolist()))
            self._cum_l = self._cum.tolist()

    def _project(self, p):
        """Arc length of the closest route point to p, never going backward."""
        x, y = float(p[0]), float(p[1])
        floor = self._arc - 0.3
        best_d, best_arc, first_arc = math.inf, None, None
        for ax, ay, sx, sy, sl, cum in self._segs:
            t = ((x - ax) * sx + (y - ay) * sy) / sl ** 2
            t = 0.0 if t < 0 else (1.0 if t > 1 else t)
            arc = cum + t * sl
            if first_arc is None:
                first_arc = arc
            if arc >= floor:
                d = math.hypot(ax + t * sx - x, ay + t * sy - y)
                if d < best_d:
                    best_d, best_arc = d, arc
        self._arc = max(self._arc, best_arc if best_arc is not None else first_arc)
        return self._arc

    def _point(self, s):
        cum = self._cum_l
        s = min(max(float(s), 0.0), cum[-1])
        i = min(max(bisect_left(cum, s) - 1, 0), len(self._segs) - 1)
        ax, ay, sx, sy, sl, c = self._segs[i]
        f = (s - c) / sl
        return ax + f * sx, ay + f * sy

    def act(self, info) -> np.ndarray:
        rc = self.rc
        pose = info["robot_pose"]
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        goal = info["goal"]
        gx, gy = float(goal[0]), float(goal[1])
        c, s = math.cos(yaw), math.sin(yaw)
        tgx, tgy = gx - x, gy - y
        dist_goal = math.hypot(tgx, tgy)
        if dist_goal < self.stop_m:
            return np.zeros(3, np.float32)
        self._prepare(info["route"])
        near_goal = dist_goal < 1.0
        if len(self._route) < 2:
            tx, ty = gx, gy
        else:
            arc = self._project((x, y))
            cum = self._cum_l
            # head straight for the goal only on the route's last segment (a wall may separate a
            # goal that is close in a straight line)
            near_goal = near_goal and arc >= cum[-2] - self.corner_m
            if near_goal:
                tx, ty = gx, gy
            else:
                # never cut a corner: the lookahead stops at the next route vertex until the
                # robot is within corner_m of it (route vertices keep the robot radius)
                nxt = cum[bisect_right(cum, arc + self.corner_m)
                          if arc + self.corner_m < cum[-1] else -1]
                tx, ty = self._point(min(arc + self.lookahead_m, nxt))
        err = math.atan2(ty - y, tx - x) - yaw
        err = (err + math.pi) % _TWO_PI - math.pi
        yaw_cmd = min(max(err, -rc.yaw_max_rad), rc.yaw_max_rad)
        if near_goal:
            gb0, gb1 = c * tgx + s * tgy, -s * tgx + c * tgy
            fwd = min(max(gb0, 0.0 if abs(err) > self.align_rad else rc.fwd_min_m), rc.fwd_max_m)
            lat = min(max(gb1, -rc.lat_max_m), rc.lat_max_m) if abs(err) < 1.2 else 0.0
            return np.array([fwd, lat, yaw_cmd], np.float32)
        fwd = rc.fwd_max_m * max(0.0, math.cos(err)) ** 2 if abs(err) < self.align_rad else 0.0
        return np.array([fwd, 0.0, yaw_cmd], np.float32)
