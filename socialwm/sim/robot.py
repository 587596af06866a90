"""Robot physics: a pymunk disc that slides along static wall segments.

The command is a body-frame displacement (fwd_m, lat_m, yaw_rad) over one step. Translation is
driven as a constant world-frame velocity (the heading of x_t) over `substeps` pymunk steps, so
in free space the realized pose change equals the command exactly; yaw is set kinematically.
"""
from __future__ import annotations

import math

import numpy as np
import pymunk

from socialwm.sim.geodesic import WallProbe, min_wall_distance, point_segment_distance

FREE_MARGIN_M = 0.01     # a swept disc this far from every wall cannot touch one in pymunk
_TWO_PI = 2 * math.pi


def wrap_angle(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def wrap_angle_f(a: float) -> float:
    """wrap_angle for a Python float (same result, no numpy)."""
    return (a + math.pi) % _TWO_PI - math.pi


def body_frame_f(x0, y0, th0, x1, y1, th1) -> tuple[float, float, float]:
    c, s = math.cos(th0), math.sin(th0)
    dx, dy = x1 - x0, y1 - y0
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle_f(th1 - th0)


def body_frame(pose0: np.ndarray, pose1: np.ndarray) -> np.ndarray:
    """Pose change x0 -> x1 in the body frame of x0: (fwd_m, lat_m, yaw_rad)."""
    return np.array(body_frame_f(float(pose0[0]), float(pose0[1]), float(pose0[2]),
                                 float(pose1[0]), float(pose1[1]), float(pose1[2])))


class RobotPhysics:
    """One pymunk Space per scene; the robot body is re-created per episode."""

    def __init__(self, walls: np.ndarray, radius_m: float, step_s: float, substeps: int = 4,
                 grid=None, probe: WallProbe | None = None):
        self.walls = np.asarray(walls, np.float64)
        self.grid = grid            # optional NavGrid: its clearance bounds wall distance cheaply
        self.probe = probe if probe is not None or grid is None else WallProbe(self.walls, grid)
        self.radius_m = float(radius_m)
        self.step_s = float(step_s)
        self.substeps = int(substeps)
        self.space = pymunk.Space()
        self.space.collision_slop = 1e-4
        self.space.collision_bias = pow(1.0 - 0.5, 60.0)
        self.space.iterations = 20
        static = self.space.static_body
        for a, b in self.walls:
            seg = pymunk.Segment(static, tuple(a), tuple(b), 0.0)
            seg.friction = 0.0
            seg.elasticity = 0.0
            self.space.add(seg)
        self.body = None
        self.pose = np.zeros(3)

    @property
    def pose(self) -> np.ndarray:
        return self._pose

    @pose.setter
    def pose(self, value) -> None:
        self._pose = np.asarray(value, np.float64).reshape(3).copy()
        self._x, self._y, self._th = self._pose.tolist()

    def reset(self, pose) -> None:
        if self.body is not None:
            self.space.remove(self.body, self.shape)
        self.body = pymunk.Body(1.0, float("inf"))
        self.body.position = (float(pose[0]), float(pose[1]))
        self.shape = pymunk.Circle(self.body, self.radius_m)
        self.shape.friction = 0.0
        self.shape.elasticity = 0.0
        self.space.add(self.body, self.shape)
        self.pose = pose

    def _wall_dist(self, x: float, y: float) -> float:
        if self.probe is not None:
            return self.probe.min_dist(x, y)
        return float(point_segment_distance(np.array([[x, y]]), self.walls).min())

    def move(self, translation_xy: np.ndarray, yaw_rad: float) -> tuple[np.ndarray, bool]:
        """Translate by world-frame translation_xy (sliding on walls) and turn by yaw_rad.
        Returns (new pose (3,), wall_contact)."""
        return self.move_xy(float(translation_xy[0]), float(translation_xy[1]), float(yaw_rad))

    def move_xy(self, tx: float, ty: float, yaw_rad: float) -> tuple[np.ndarray, bool]:
        """move() with Python floats."""
        x0, y0 = self._x, self._y
        contact = False
        if tx != 0.0 or ty != 0.0:
            ex, ey = x0 + tx, y0 + ty
            grid = self.grid
            if grid is not None and grid.clearance_lb_xy(x0, y0) > \
                    self.radius_m + math.hypot(tx, ty) + FREE_MARGIN_M:
                # the swept disc stays clear of every wall: pymunk would move it exactly
                x1, y1, free, stepped = ex, ey, True, False
            else:
                body = self.body
                body.position = (x0, y0)
                dt = self.step_s / self.substeps
                v = (tx / self.step_s, ty / self.step_s)
                for _ in range(self.substeps):
                    body.velocity = v
                    self.space.step(dt)
                x1, y1 = body.position
                free = abs(x1 - ex) < 1e-6 and abs(y1 - ey) < 1e-6
                if free:
                    x1, y1 = ex, ey                           # free space: exact command
                stepped = True
            # pymunk resolves a contact one substep late: always check the end position
            near = grid is None or grid.clearance_lb_xy(x1, y1) < self.radius_m
            if not free or (near and self._wall_dist(x1, y1) < self.radius_m - 1e-4):
                contact = True
                x1, y1 = self._depenetrate(np.array([x1, y1]), np.array([x0, y0])).tolist()
                stepped = True
            if stepped:
                self.body.position = (x1, y1)
                self.body.velocity = (0.0, 0.0)
        else:
            x1, y1 = x0, y0
        th1 = wrap_angle_f(self._th + yaw_rad)
        self._pose = np.array([x1, y1, th1])
        self._x, self._y, self._th = x1, y1, th1
        return self._pose.copy(), contact

    def set_pose(self, pose) -> None:
        self.pose = pose
        self.body.position = (float(pose[0]), float(pose[1]))
        self.body.velocity = (0.0, 0.0)

    def _depenetrate(self, p: np.ndarray, fallback: np.ndarray) -> np.ndarray:
        """Push the centre out of any wall it is closer to than radius; if that fails, stay."""
        probe = self.probe if self.probe is not None and self.probe.reach_m > self.radius_m else None
        for _ in range(4):
            if probe is not None:                      # exact within the probe's reach
                dk, k = probe.nearest(float(p[0]), float(p[1]))
            else:
                d = point_segment_distance(p[None], self.walls)[0]
                k = int(np.argmin(d))
                dk = d[k]
            if dk >= self.radius_m - 1e-4:
                return p
            a, b = self.walls[k]
            ab = b - a
            t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
            q = a + t * ab
            n = p - q
            nn = np.linalg.norm(n)
            n = n / nn if nn > 1e-9 else np.array([-ab[1], ab[0]]) / np.linalg.norm(ab)
            p = q + n * (self.radius_m + 1e-5)
        d = probe.min_dist(float(p[0]), float(p[1])) if probe is not None else \
            point_segment_distance(p[None], self.walls).min()
        if d >= self.radius_m - 1e-4:
            return p
        return fallback

    def wall_distance(self) -> float:
        return float(min_wall_distance(self.pose[None, :2], self.walls)[0])
