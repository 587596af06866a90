"""A memory of the pedestrians the depth camera saw, and a guard on the candidates that walk into them: part of
the `social_wm_plus` row (ours, not the paper's; `RecoveryConfig.depth_guard`).

Why. The world model's safety residual misses some pedestrians: a robot walking at full speed into one coming
head-on in view, and, after turning, into one it saw a moment ago standing beside it, now outside the camera's
90 degrees (docs/method.md, "Social-WM+"). A robot carries a depth camera (the learned baselines navigate on
its row), and it knows the scene's map, so it can tell what is not a wall.

What. Every step the camera's depth row (`socialwm.sim.render.depth_scan`, the rays the learned baselines see)
is compared with the same rays cast on the map's walls alone: a run of rays that stops well short of the wall
is a pedestrian, at the hit point of its ray of least range plus one pedestrian radius along it. Detections are
matched to the remembered tracks (nearest within `guard_assoc_m`), whose velocity follows the matched positions; a
track lives `guard_memory_steps` steps after its last detection, moving on its velocity for at most
`GUARD_COAST_STEPS` of them, and is dropped sooner when the camera looks where it should be and sees past it.
A candidate chunk is refused when, at one of its steps, it brings the robot within `guard_distance_m` of a
track's predicted position and nearer to it than standing still would; standing is never refused (our
pedestrians stop short of a robot that stands), so with every candidate refused the robot waits.

The pedestrians' positions enter only the depth ray cast, as they enter a depth camera's image: nothing
else of the simulator's state reaches the guard.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from socialwm.sim.render import depth_scan, ray_offsets

GUARD_COAST_STEPS = 4        # steps an unseen track keeps moving on its velocity (then it stands)
GUARD_HIT_MARGIN_M = 0.15    # a ray this much shorter than the map's wall is a pedestrian hit
GUARD_MAX_SPEED = 2.0        # m/s, the velocity estimate's bound


@dataclass
class Track:
    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    seen: int = 0            # the step of its last detection
    edge: int = 0            # that detection touched the view's left (+1) or right (-1) edge: it may stand farther out


@dataclass
class GuardState:
    walls: np.ndarray
    tracks: list = field(default_factory=list)
    step: int = -1


class DepthGuard:
    """cfg: RecoveryConfig (depth_guard, guard_distance_m, guard_memory_steps, guard_assoc_m); the camera's
    field of view, the pedestrians' radius and the step length from the simulator's config."""

    def __init__(self, cfg, sim_cfg, rays: int = 64, max_depth_m: float = 10.0):
        self.refuse = bool(cfg.depth_guard)      # False: the memory only (personal_space_m's give-way reads it)
        self.distance_m = float(cfg.guard_distance_m)
        self.memory_steps = int(cfg.guard_memory_steps)
        self.assoc_m = float(cfg.guard_assoc_m)
        self.hfov = math.radians(float(sim_cfg.camera.hfov_deg))
        self.xc = ray_offsets(rays, sim_cfg.camera.hfov_deg)
        self.max_m = float(max_depth_m)
        self.radius_m = float(sim_cfg.humans.radius_m)
        self.step_s = float(sim_cfg.robot.step_s)

    def start(self, walls) -> GuardState:
        return GuardState(np.asarray(walls, np.float64))

    # ---- perception -------------------------------------------------------------------------------------
    def detect(self, walls, pose, depth: np.ndarray) -> list[tuple[float, float, int]]:
        """World (x, y, edge) of the pedestrians in one depth row (R,) taken at `pose`: the runs of rays that stop
        GUARD_HIT_MARGIN_M short of the map's walls; edge +1 / -1 when the run starts at the leftmost / ends at the
        rightmost ray (the pedestrian is cut by the view's edge), else 0."""
        walls_only = depth_scan(walls, pose, np.zeros((0, 2)), self.xc, self.max_m, self.radius_m)
        hit = np.asarray(depth, np.float64) < walls_only - GUARD_HIT_MARGIN_M
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(th), math.sin(th)
        out, r, n = [], 0, len(hit)
        while r < n:
            if not hit[r]:
                r += 1
                continue
            end = r
            while end + 1 < n and hit[end + 1]:
                end += 1
            rng = depth[r:end + 1] * np.sqrt(1.0 + self.xc[r:end + 1] ** 2)   # range along each ray
            k = r + int(np.argmin(rng))                      # the ray nearest the cylinder's axis
            z, xc = float(depth[k]), float(self.xc[k])
            dx, dy = c + s * xc, s - c * xc                  # the ray per metre of depth (socialwm.sim.render)
            norm = math.hypot(dx, dy)
            edge = 1 if r == 0 else -1 if end == n - 1 else 0
            out.append((x + z * dx + self.radius_m * dx / norm, y + z * dy + self.radius_m * dy / norm, edge))
            r = end + 1
        return out

    def _position(self, t: Track, step: int) -> tuple[float, float]:
        dt = min(max(step - t.seen, 0), GUARD_COAST_STEPS) * self.step_s
        return t.x + t.vx * dt, t.y + t.vy * dt

    def sense(self, gs: GuardState, step: int, pose, humans_xy) -> None:
        """The camera's depth row at `pose` (the pedestrians `humans_xy` (N, 2) occlude its rays, as they do a
        depth image; nothing else of them is read), then `observe`."""
        depth = depth_scan(gs.walls, pose, np.asarray(humans_xy, np.float64).reshape(-1, 2), self.xc, self.max_m,
                           self.radius_m)
        self.observe(gs, step, pose, depth)

    def observe(self, gs: GuardState, step: int, pose, depth: np.ndarray) -> None:
        """Update the memory with the depth row taken at `pose` at `step`."""
        dets = self.detect(gs.walls, pose, depth)
        tracks = [(t, *self._position(t, step)) for t in gs.tracks]   # predicted where they should be now
        used, gone = set(), set()                            # indices into tracks (= the old gs.tracks)
        for dx_, dy_, edge in dets:
            best, best_d = None, self.assoc_m
            for j, (_t, px, py) in enumerate(tracks):
                d = math.hypot(dx_ - px, dy_ - py)
                if j not in used and d < best_d:
                    best, best_d = j, d
            if best is None:
                gs.tracks.append(Track(dx_, dy_, seen=step, edge=edge))
                continue
            used.add(best)
            t = tracks[best][0]
            gap = max(step - t.seen, 1) * self.step_s
            vx, vy = (dx_ - t.x) / gap, (dy_ - t.y) / gap
            sp = math.hypot(vx, vy)
            if sp > GUARD_MAX_SPEED:
                vx, vy = vx * GUARD_MAX_SPEED / sp, vy * GUARD_MAX_SPEED / sp
            t.vx, t.vy = 0.5 * (t.vx + vx), 0.5 * (t.vy + vy)
            t.x, t.y, t.seen, t.edge = dx_, dy_, step, edge
        x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
        for j, (t, px, py) in enumerate(tracks):
            if j in used:
                continue
            if step - t.seen > self.memory_steps:
                gone.add(j)
                continue
            # the camera looks where the track should be and sees past it: it is gone
            bearing = (math.atan2(py - y, px - x) - th + math.pi) % (2 * math.pi) - math.pi
            if abs(bearing) < 0.5 * self.hfov - 0.05:
                ahead = math.cos(bearing) * math.hypot(px - x, py - y)     # its depth along the axis
                k = int(np.argmin(np.abs(self.xc + math.tan(bearing))))     # the ray toward it (xc > 0: right)
                if depth[k] > ahead + 2 * self.radius_m:
                    gone.add(j)
        gs.tracks = [t for j, t in enumerate(gs.tracks) if j not in gone]    # new tracks come after the old
        gs.step = step

    def edges(self, gs: GuardState) -> np.ndarray:
        """(J,) int: each remembered pedestrian's `Track.edge`."""
        return np.array([t.edge for t in gs.tracks], np.int64)

    def predicted(self, gs: GuardState, horizon: int) -> np.ndarray:
        """(J, horizon + 1, 2) each remembered pedestrian's predicted position now and after each of the next steps."""
        return np.array([[self._position(t, gs.step + i) for i in range(horizon + 1)] for t in gs.tracks],
                        np.float64).reshape(-1, horizon + 1, 2)

    # ---- the guard --------------------------------------------------------------------------------------
    def refused(self, gs: GuardState, pose, chunks: torch.Tensor) -> torch.Tensor:
        """(K,) bool: the chunks (K, H, 3) that bring the robot within guard_distance_m of a remembered
        pedestrian's predicted position, nearer than standing still at `pose` would."""
        from socialwm.kinematics import integrate_chunk

        k, h = chunks.shape[0], chunks.shape[1]
        if not gs.tracks:
            return torch.zeros(k, dtype=torch.bool)
        xy = integrate_chunk(chunks.double(), torch.as_tensor(np.asarray(pose, np.float64)))[:, 1:, :2]  # (K, H, 2)
        ped = torch.from_numpy(self.predicted(gs, h)[:, 1:])                                            # (J, H, 2)
        here = torch.as_tensor(np.asarray(pose, np.float64)[:2])
        d = (xy[:, None] - ped[None]).norm(dim=-1)                                                     # (K, J, H)
        d_stand = (ped - here).norm(dim=-1)[None]                                                      # (1, J, H)
        return ((d < self.distance_m) & (d < d_stand - 1e-6)).flatten(1).any(dim=1)
