"""Place a view's depth row on the scene's walls-only map (a likelihood field, as in scan-matching localisers).

The walls are drawn on a `match_res_m` raster and its distance transform gives every point's distance to the
nearest wall. A candidate pose's score is the mean, over the rays whose depth is below the range, of
min(d, match_clip_m)^2 with d that distance at the ray's end point: 0 when every ray ends on a wall.
Candidates are the navigable map cells (`NavGrid.free`) at `yaw_bins` headings; the best is refined on a
small grid of finer steps.

`localise_route` places the nodes of a topological memory one after the other from the robot's start
(node 0 is the start: only its heading is searched), each within `search_radius` node spacings of the one
before, with a prior toward the point one spacing ahead along that node's heading (a node image faces along
the route, toward the next node). `localise_goal` searches the whole map for one image (no memory).
Pure numpy over a scene's walls and navigation grid; no model, no pedestrians.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from socialwm.sim.render import ray_offsets


class WallMatcher:
    """walls (S, 2, 2) [m]; grid: the scene's NavGrid (its navigable cells are the candidate positions);
    cfg: LocaliserConfig; hfov_deg: the camera's field of view (the rays of its depth row)."""

    def __init__(self, walls, grid, cfg, hfov_deg: float):
        self.cfg, self.res = cfg, float(cfg.match_res_m)
        self.xc = ray_offsets(cfg.rays, hfov_deg)
        w = np.asarray(walls, np.float64).reshape(-1, 2, 2)
        ends = w.reshape(-1, 2) if len(w) else np.zeros((1, 2))
        self.lo = ends.min(axis=0) - 1.0
        cols, rows = np.ceil((ends.max(axis=0) + 1.0 - self.lo) / self.res).astype(int) + 1
        raster = np.full((rows, cols), 255, np.uint8)
        for seg in w:
            p = np.round((seg - self.lo) / self.res).astype(np.int32)
            cv2.line(raster, (int(p[0, 0]), int(p[0, 1])), (int(p[1, 0]), int(p[1, 1])), 0, 1)
        self.dist = cv2.distanceTransform(raster, cv2.DIST_L2, 5).astype(np.float32) * self.res
        r, c = np.nonzero(grid.free)
        self.free_xy = np.stack([grid.origin[0] + (c + 0.5) * grid.res_m, grid.origin[1] + (r + 0.5) * grid.res_m], 1)
        self.yaws = np.arange(cfg.yaw_bins) * (2 * math.pi / cfg.yaw_bins)

    def score(self, poses: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """poses (P, 3) x, y, yaw; depth (R,) [m] along the optical axis -> (P,) score (lower = better)."""
        hit = depth < self.cfg.max_depth_m - 1e-3
        if not hit.any():
            return np.zeros(len(poses))
        z, xc = depth[hit], self.xc[hit]
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        ex = poses[:, :1] + z * (c + s * xc)          # the ray per metre of depth (socialwm.sim.render)
        ey = poses[:, 1:2] + z * (s - c * xc)
        H, W = self.dist.shape
        ci = np.clip(((ex - self.lo[0]) / self.res).astype(np.int64), 0, W - 1)
        ri = np.clip(((ey - self.lo[1]) / self.res).astype(np.int64), 0, H - 1)
        return (np.minimum(self.dist[ri, ci], self.cfg.match_clip_m) ** 2).mean(axis=1)

    def candidates(self, xy: np.ndarray) -> np.ndarray:
        """(P, 3): every position of xy (n, 2) at every heading bin."""
        return np.concatenate([np.repeat(xy, len(self.yaws), axis=0), np.tile(self.yaws, len(xy))[:, None]], axis=1)

    def best(self, poses: np.ndarray, depth: np.ndarray, extra: np.ndarray | None = None) -> tuple[np.ndarray, float]:
        """The lowest-scoring pose of `poses` (plus `extra` (P,) cost), refined; (pose (3,), its score)."""
        cost = self.score(poses, depth) + (0.0 if extra is None else extra)
        pose = poses[int(np.argmin(cost))]
        step = np.array([self.cfg.refine_m, self.cfg.refine_m, math.radians(self.cfg.refine_deg)])
        offsets = np.stack(np.meshgrid(*[np.arange(-2, 3)] * 3, indexing="ij"), -1).reshape(-1, 3) * step
        fine = pose + offsets
        s = self.score(fine, depth)
        k = int(np.argmin(s))
        out = fine[k].copy()
        out[2] = (out[2] + math.pi) % (2 * math.pi) - math.pi
        return out, float(s[k])

    def localise_goal(self, depth: np.ndarray) -> tuple[np.ndarray, float]:
        """One view anywhere on the map: (pose (3,), score)."""
        return self.best(self.candidates(self.free_xy), depth)

    def _top(self, poses: np.ndarray, cost: np.ndarray, n: int, apart_m: float = 0.3,
             apart_rad: float = math.radians(20)) -> list[int]:
        """Indices of up to n lowest-cost poses, each at least apart_m or apart_rad from the ones before."""
        out = []
        for i in np.argsort(cost, kind="stable"):
            p = poses[i]
            if all(math.hypot(p[0] - poses[j][0], p[1] - poses[j][1]) >= apart_m
                   or abs((p[2] - poses[j][2] + math.pi) % (2 * math.pi) - math.pi) >= apart_rad for j in out):
                out.append(int(i))
                if len(out) == n:
                    break
        return out

    def localise_route(self, depths: np.ndarray, start_xy, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
        """depths (N, R): the memory's node views in order, node 0 at the robot's start position ->
        ((N, 3) poses, (N,) scores) of the best chain. A beam of `beam` chains: each is extended by its node's
        `beam` best distinct poses (searched within search_radius x spacing of its last node, the prior pulling
        toward one spacing ahead along that node's heading), and the `beam` chains of lowest summed score +
        prior survive; so a node placed wrongly can be corrected by the nodes after it."""
        cfg, beam = self.cfg, max(1, int(self.cfg.beam))
        start = np.asarray(start_xy, np.float64)[:2]
        cand = self.candidates(start[None])           # node 0: the start is known; only its heading is searched
        cost = self.score(cand, depths[0])
        chains = []
        for i in self._top(cand, cost, beam):
            pose, score = self.best(cand[i:i + 1], depths[0])
            pose[:2] = start
            chains.append((score, [pose], [score]))
        for depth in depths[1:]:
            grown = []
            for total, poses, scores in chains:
                prev = poses[-1]
                near = self.free_xy[np.hypot(*(self.free_xy - prev[:2]).T) <= cfg.search_radius * spacing_m]
                cand = self.candidates(near if len(near) else prev[None, :2])
                ahead = prev[:2] + spacing_m * np.array([math.cos(prev[2]), math.sin(prev[2])])
                prior = cfg.prior_weight * ((cand[:, :2] - ahead) ** 2).sum(axis=1)
                cost = self.score(cand, depth) + prior
                for i in self._top(cand, cost, beam):
                    pose, score = self.best(cand[i:i + 1], depth)
                    pen = cfg.prior_weight * float(((pose[:2] - ahead) ** 2).sum())
                    grown.append((total + score + pen, poses + [pose], scores + [score]))
            grown.sort(key=lambda c: c[0])
            chains = grown[:beam]
        self.chains = [np.stack(c[1]) for c in chains]          # best first (`goal_hypotheses`)
        _, poses, scores = chains[0]
        return np.stack(poses), np.asarray(scores)

    def goal_hypotheses(self, depth: np.ndarray, n: int, apart_m: float = 0.3) -> np.ndarray:
        """(k, 3), k <= n: the best distinct poses of one view anywhere on the map (each refined), best first."""
        cand = self.candidates(self.free_xy)
        cost = self.score(cand, depth)
        return np.stack([self.best(cand[i:i + 1], depth)[0] for i in self._top(cand, cost, n, apart_m, 2 * math.pi)])
