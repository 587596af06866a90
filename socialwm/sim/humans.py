"""Pedestrians: ORCA (pyrvo) discs walking geodesic waypoint routes, walls as obstacles.

Kinds of spawn, so that the robot's route is contested:
  oncoming  placed ahead on the robot's route, walking back past the robot's start to an
            anchor beyond it
  crossing  placed beside the route, walking through a point of it, timed to arrive there
            about when the robot does, then on to an anchor beyond
  wander    anchor to anchor anywhere
After its last waypoint (an anchor: every route ends at one) a human picks a random anchor and
follows the anchor-to-anchor route (cached per scene); a human that has not moved 0.3 m for
`stuck_steps` replans, and after three times that picks a new goal. Every ORCA move is checked:
a move that crosses a wall or ends within radius - 0.02 m of one is undone, and a move toward the
robot stops `robot_clearance_m` from its centre (ORCA would leave half of that avoidance to the
robot).
"""
from __future__ import annotations

import bisect
import math

import numpy as np
import pyrvo

from socialwm.sim import geodesic as G

ROUTE_RADIUS_M = 0.33      # routes keep this clearance from walls (human radius + slack)
WALL_TOL_M = 0.02
N_ANCHORS = 16
ROBOT_FAR = (1e4, 1e4)


def anchors(scene, res_m: float) -> np.ndarray:
    """(K,2) well-spread navigable points of the human grid (farthest point sampling)."""
    key = ("anchors", round(res_m, 4))
    if key not in scene.grids:
        g = G.get_grid(scene, ROUTE_RADIUS_M, res_m)
        rng = np.random.default_rng(scene.seed + 1)
        pts = g.node_xy[g.clearance.ravel()[g.cell_of_node] >= 0.5]
        if len(pts) < N_ANCHORS:
            pts = g.node_xy
        chosen = [int(rng.integers(len(pts)))]
        d = np.hypot(*(pts - pts[chosen[0]]).T)
        for _ in range(N_ANCHORS - 1):
            chosen.append(int(np.argmax(d)))
            d = np.minimum(d, np.hypot(*(pts - pts[chosen[-1]]).T))
        scene.grids[key] = pts[chosen].copy()
    return scene.grids[key]


def anchor_field(scene, res_m: float, k: int) -> G.Field:
    key = ("anchor_field", round(res_m, 4), int(k))
    if key not in scene.grids:
        scene.grids[key] = G.distance_field(G.get_grid(scene, ROUTE_RADIUS_M, res_m),
                                            anchors(scene, res_m)[k])
    return scene.grids[key]


def anchor_route(scene, res_m: float, j: int, k: int) -> np.ndarray:
    """Route (K,2) from anchor j to anchor k without its start point; cached on the scene
    (every route ends at an anchor, so a human that arrives starts its next route here)."""
    key = ("anchor_routes", round(res_m, 4))
    cache = scene.grids.setdefault(key, {})
    wp = cache.get((j, k))
    if wp is None:
        wp, _ = G.route(anchor_field(scene, res_m, k), anchors(scene, res_m)[j])
        wp = wp[1:] if len(wp) > 1 else wp
        wp.setflags(write=False)
        cache[(j, k)] = wp
    return wp


def warm_anchor_routes(scene, res_m: float) -> None:
    """Compute and cache every anchor-to-anchor route of a scene (what a long run ends up with; each is
    otherwise computed the first time a pedestrian needs it)."""
    for j in range(N_ANCHORS):
        for k in range(N_ANCHORS):
            if j != k:
                anchor_route(scene, res_m, j, k)


def arc_table(wp: np.ndarray) -> tuple:
    """(segments (K-1, 2), their lengths, cumulative arc lengths as a list) of polyline wp (K,2), for
    point_at_arc on one polyline many times."""
    seg = np.diff(wp, axis=0)
    L = np.hypot(seg[:, 0], seg[:, 1])
    return seg, L, np.concatenate([[0.0], np.cumsum(L)]).tolist()


def point_at_arc(wp: np.ndarray, s: float, table: tuple | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent at arc length s along polyline wp (K,2); `table`: arc_table(wp)."""
    seg, L, cum = arc_table(wp) if table is None else table
    s = min(max(float(s), 0.0), cum[-1])
    i = min(max(bisect.bisect_left(cum, s) - 1, 0), len(L) - 1)
    li = max(L[i], 1e-9)
    return wp[i] + (s - cum[i]) / li * seg[i], seg[i] / li


def _row_band(grid, y: float, half_m: float) -> tuple[int, int]:
    """The node id range [lo, hi) of the nodes whose y is within half_m of y (node ids run row by row)."""
    ys = grid._py.get("node_y")
    if ys is None:
        ys = grid._py["node_y"] = np.ascontiguousarray(grid.node_xy[:, 1])
    return int(np.searchsorted(ys, y - half_m, "left")), int(np.searchsorted(ys, y + half_m, "right"))


def spawn_humans(scene, hcfg, res_m: float, rng: np.random.Generator, n: int,
                 robot_start: np.ndarray, robot_route: np.ndarray, speed_ratio: float = 1.0):
    """Spec list of n humans: dicts with start, waypoints, speed_m_per_step, rgb, kind."""
    grid = G.get_grid(scene, ROUTE_RADIUS_M, res_m)
    A = anchors(scene, res_m)
    L = G.path_length(robot_route)
    arc = arc_table(robot_route)
    humans, placed = [], []

    def ok(p):
        if np.hypot(*(p - robot_start[:2])) < 1.8:
            return False
        return all(np.hypot(*(p - q)) > 0.9 for q in placed)

    def to_anchor(p, direction=None, start=None):
        """Route to an anchor > 2.5 m from p (the one most along `direction` if given),
        starting at `start` (default p)."""
        d = np.hypot(*(A - p).T)
        cand = np.flatnonzero(d > 2.5)
        if len(cand) == 0:
            cand = np.arange(len(A))
        if direction is not None:
            score = ((A[cand] - p) @ direction) / np.maximum(d[cand], 1e-9)
            k = int(cand[np.argmax(score + rng.uniform(0, 0.3, len(cand)))])
        else:
            k = int(rng.choice(cand))
        wp, _ = G.route(anchor_field(scene, res_m, k), p if start is None else start)
        return wp

    for _ in range(n):
        speed = hcfg.speed_m_per_step * rng.uniform(1 - hcfg.speed_jitter, 1 + hcfg.speed_jitter)
        u = rng.random()
        kind = "oncoming" if u < hcfg.oncoming_prob else (
            "crossing" if u < hcfg.oncoming_prob + hcfg.crossing_prob else "wander")
        wp = None
        for _try in range(8):
            if kind == "oncoming" and L > 2.0:
                P, _ = point_at_arc(robot_route, rng.uniform(max(2.5, 0.4 * L), max(2.6, L)), arc)
                s = grid.node_xy[grid.node(P)]
                if not ok(s):
                    continue
                back = robot_start[:2] - s
                wp = to_anchor(robot_start[:2], direction=back / max(np.hypot(*back), 1e-9),
                               start=s)
            elif kind == "crossing" and L > 2.0:
                s_arc = rng.uniform(1.5, min(L - 0.3, 7.0))
                P, tang = point_at_arc(robot_route, s_arc, arc)
                P = grid.node_xy[grid.node(P)]
                dist = float(np.clip(s_arc * speed / (0.25 * speed_ratio) * rng.uniform(0.8, 1.2),
                                     1.2, 5.0))
                # nodes dist +- 0.6 m from P (the squared distance preselects a superset, cheaper than hypot)
                # among the band of node rows within that distance of P's y (node ids are row-major, so
                # the band is one id range and the ids stay ascending)
                lo, hi = _row_band(grid, float(P[1]), dist + 0.6 + 1e-3)
                rel = grid.node_xy[lo:hi] - P
                r2 = rel[:, 0] * rel[:, 0] + rel[:, 1] * rel[:, 1]
                near = np.flatnonzero((r2 < (dist + 0.6 + 1e-6) ** 2) & (r2 > max(dist - 0.6 - 1e-6, 0.0) ** 2))
                d = np.hypot(rel[near, 0], rel[near, 1])
                ring = np.abs(d - dist) < 0.6
                cand, d = near[ring] + lo, d[ring]      # ascending node ids, their distances
                if len(cand) == 0:
                    continue
                pick = rng.choice(len(cand), min(40, len(cand)), replace=False)
                cand, d = cand[pick], d[pick]
                vis = G.visible_from(grid, P, grid.node_xy[cand], component=True)
                cand, d = cand[vis], d[vis]
                if len(cand) == 0:
                    continue
                dirs = (grid.node_xy[cand] - P) / d[:, None]
                perp = np.abs(dirs @ tang)                         # 0 = perpendicular
                s = grid.node_xy[cand[np.argmin(perp + rng.uniform(0, 0.4, len(cand)))]]
                if not ok(s):
                    continue
                through = (P - s) / max(np.hypot(*(P - s)), 1e-9)
                wp = np.concatenate([s[None], to_anchor(P, direction=through)])
            else:
                s = G.sample_point(grid, rng, 0.4)
                if not ok(s):
                    continue
                wp = to_anchor(s)
            break
        if wp is None:
            continue
        placed.append(wp[0])
        humans.append({"kind": kind, "start": wp[0].tolist(), "waypoints": wp[1:].tolist(),
                       "speed_m_per_step": float(speed),
                       "rgb": rng.integers(30, 230, 3).tolist()})
    return humans


def orca_simulator(scene, hcfg, step_s: float, n: int, sims: dict | None = None):
    """A pyrvo simulator of the scene's walls with n humans and the robot as agents (agents' state is set by
    Crowd). Given `sims`, one of the same scene, agent count and ORCA settings is reused (its obstacle tree
    is the costly part), else built and kept there."""
    key = (scene.scene_id, int(n), float(step_s), float(hcfg.orca_neighbor_dist_m),
           float(hcfg.orca_time_horizon_s), float(hcfg.radius_m))
    sim = sims.get(key) if sims is not None else None
    if sim is None:
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(step_s)
        sim.set_agent_defaults(hcfg.orca_neighbor_dist_m, 10, hcfg.orca_time_horizon_s, 1.0,
                               hcfg.radius_m, 2.0)
        for poly in scene.polygons:
            sim.add_obstacle([tuple(v) for v in poly])
        sim.process_obstacles()
        for _ in range(int(n) + 1):
            sim.add_agent(ROBOT_FAR)
        if sims is not None:
            if len(sims) > 64:
                sims.clear()
            sims[key] = sim
    return sim


class Crowd:
    """Humans of one episode. step(robot_xy, robot_vel) -> positions (N,2).

    pyrvo's clear_agents() leaves its agent k-d tree pointing at deleted agents (wrong
    neighbours once the agent count shrinks), so agents are never removed from a simulator.
    Given `sims` (a dict its owner keeps across episodes), a simulator of the same scene, agent
    count and ORCA settings is reused: its obstacles stay, and every agent's position, velocity,
    preferred velocity, speed and radius are set as a fresh simulator's would be (the rest of an
    ORCA agent's state is recomputed every step), which saves building the obstacle tree."""

    def __init__(self, scene, hcfg, res_m: float, step_s: float, robot_radius_m: float,
                 spec: list, rng: np.random.Generator, sims: dict | None = None):
        self.scene, self.cfg, self.res_m, self.step_s = scene, hcfg, res_m, step_s
        self.walls = scene.walls
        self.grid = G.get_grid(scene, ROUTE_RADIUS_M, res_m)
        self.probe = G.get_wall_probe(scene, res_m)
        self.rng = rng
        self.n_replans = 0
        self.n = len(spec)
        self.radius_m = hcfg.radius_m
        self.pos = np.array([h["start"] for h in spec], np.float64).reshape(-1, 2)
        self.speed = np.array([h["speed_m_per_step"] for h in spec], np.float64) / step_s  # m/s
        self.rgb = np.array([h["rgb"] for h in spec], np.uint8).reshape(-1, 3)
        self.routes = [np.array(h["waypoints"], np.float64).reshape(-1, 2) for h in spec]
        self.wp_index = [0] * self.n
        self.stuck = [0] * self.n
        self.awareness = float(hcfg.robot_awareness)
        self.clearance_m = float(hcfg.robot_clearance_m)
        self.robot_radius_m = robot_radius_m
        # Python-float mirrors of the per-human state for the step loop
        self._xy = self._prev_xy = self.pos.tolist()
        self._anchor = [list(p) for p in self._xy]
        self._speed = self.speed.tolist()
        self._routes = [r.tolist() for r in self.routes]
        sim = orca_simulator(scene, hcfg, step_s, self.n, sims)
        for i in range(self.n):
            sim.set_agent_position(i, tuple(self._xy[i]))
            sim.set_agent_velocity(i, (0.0, 0.0))
            sim.set_agent_pref_velocity(i, (0.0, 0.0))
            sim.set_agent_max_speed(i, self._speed[i] * 1.2)
            sim.set_agent_radius(i, self.radius_m)
        self.robot_agent = ra = self.n
        sim.set_agent_position(ra, ROBOT_FAR)
        sim.set_agent_velocity(ra, (0.0, 0.0))
        sim.set_agent_pref_velocity(ra, (0.0, 0.0))
        sim.set_agent_max_speed(ra, 2.0)
        # humans' ORCA sees the robot as a disc of awareness * (robot radius + 0.2 m)
        sim.set_agent_radius(ra, max(self.awareness * (robot_radius_m + 0.2), 1e-3))
        self.sim = sim

    def _stop_short(self, xy, new, rx, ry):
        """Cut each human's move to the largest fraction that keeps its centre clearance_m from
        the robot's (a human already closer may only move away), as the keep-out gate cuts the
        robot's moves in collection. ORCA alone leaves half of an avoidance to the robot, which a
        standing robot never takes, so a pedestrian could walk into it."""
        c2 = self.clearance_m * self.clearance_m
        sim = self.sim
        for i, (x, y) in enumerate(xy):
            nx, ny = new[i]
            n2 = (nx - rx) ** 2 + (ny - ry) ** 2
            if n2 >= c2:                            # ends clear of the robot (most humans)
                continue
            wx, wy = x - rx, y - ry
            w2 = wx * wx + wy * wy
            if w2 < c2 and n2 >= w2:                # inside already, not coming closer
                continue
            dx, dy = nx - x, ny - y
            a = dx * dx + dy * dy
            if w2 < c2 or a < 1e-18:
                f = 0.0
            else:                                   # first crossing of the clearance circle
                b = wx * dx + wy * dy
                f = max(0.0, (-b - math.sqrt(max(b * b - a * (w2 - c2), 0.0))) / a)
            new[i] = [x + f * dx, y + f * dy]
            sim.set_agent_position(i, (new[i][0], new[i][1]))
            sim.set_agent_velocity(i, (f * dx / self.step_s, f * dy / self.step_s))

    @property
    def vel(self) -> np.ndarray:
        """(N,2) m/s velocities of the last step."""
        return (np.array(self._xy, np.float64).reshape(-1, 2)
                - np.array(self._prev_xy, np.float64).reshape(-1, 2)) / self.step_s

    @property
    def anchor_pos(self) -> np.ndarray:
        return np.array(self._anchor, np.float64).reshape(-1, 2)

    def _set_route(self, i, wp):
        self.routes[i] = wp[1:] if len(wp) > 1 else wp
        self._routes[i] = self.routes[i].tolist()
        self.wp_index[i] = 0

    def _new_goal(self, i, arrived: bool = False):
        """Route to a random anchor > 2.5 m away. A human that `arrived` at the anchor ending
        its route takes the cached anchor-to-anchor route (it stands within 0.3 m of it)."""
        self.n_replans += 1
        A = anchors(self.scene, self.res_m)
        d = np.hypot(*(A - self.pos[i]).T)
        cand = np.flatnonzero(d > 2.5)
        k = int(self.rng.choice(cand if len(cand) else np.arange(len(A))))
        if arrived:
            end = self.routes[i][-1]
            j = int(np.argmin(np.hypot(*(A - end).T)))
            if j != k and abs(A[j, 0] - end[0]) < 1e-9 and abs(A[j, 1] - end[1]) < 1e-9:
                self.routes[i] = anchor_route(self.scene, self.res_m, j, k)
                self._routes[i] = self.routes[i].tolist()
                self.wp_index[i] = 0
                return
        wp, _ = G.route(anchor_field(self.scene, self.res_m, k), self.pos[i])
        self._set_route(i, wp)

    def _replan(self, i):
        self.n_replans += 1
        goal = self.routes[i][-1]
        A = anchors(self.scene, self.res_m)
        k = int(np.argmin(np.hypot(*(A - goal).T)))
        if np.hypot(*(A[k] - goal)) < 1e-6:        # goals are anchors: cached field
            f = anchor_field(self.scene, self.res_m, k)
        else:
            f = G.distance_field(G.get_grid(self.scene, ROUTE_RADIUS_M, self.res_m), goal)
        wp, _ = G.route(f, self.pos[i])
        self._set_route(i, wp)

    def step(self, robot_xy, robot_vel_xy) -> np.ndarray:
        """Advance one step; the robot is seen at robot_xy with velocity robot_vel_xy (m/s)."""
        sim = self.sim
        n = self.n
        if n == 0:
            return self.pos.copy()
        xy, speed, step_s, stuck = self._xy, self._speed, self.step_s, self.stuck
        routes, wp_index = self._routes, self.wp_index       # updated in place by _new_goal
        hypot, set_pref = math.hypot, sim.set_agent_pref_velocity
        jiggle_after = 2 * self.cfg.stuck_steps
        for i, (x, y) in enumerate(xy):
            route = routes[i]
            k = wp_index[i]
            tx, ty = route[k]
            d = hypot(tx - x, ty - y)
            last = k == len(route) - 1
            if d < (0.3 if last else 0.45):
                if last:
                    self._new_goal(i, arrived=True)
                else:
                    wp_index[i] = k + 1
                tx, ty = routes[i][wp_index[i]]
                d = hypot(tx - x, ty - y)
            sp = speed[i]
            if stuck[i] > jiggle_after:                      # jiggle out of a deadlock
                ang = self.rng.uniform(-np.pi, np.pi)
                set_pref(i, (sp * math.cos(ang), sp * math.sin(ang)))
            else:
                f = d / (sp * step_s) if d > 0 else 0.0      # slow down on the last metres
                v = sp * f if f < 1.0 else sp
                dm = d if d > 1e-9 else 1e-9
                set_pref(i, ((tx - x) / dm * v, (ty - y) / dm * v))
        if self.awareness > 0:
            ra = self.robot_agent
            vx, vy = float(robot_vel_xy[0]), float(robot_vel_xy[1])
            sim.set_agent_position(ra, (float(robot_xy[0]), float(robot_xy[1])))
            sim.set_agent_velocity(ra, (vx, vy))
            sim.set_agent_pref_velocity(ra, (vx, vy))
        sim.do_step()
        # a move is undone when it ends within radius - tol of a wall (grid clearance bounds the
        # wall distance from below: the exact check only runs near walls) or crosses a wall
        # (only possible for a move longer than 2 * (radius - tol) between valid endpoints)
        r_ok = self.radius_m - WALL_TOL_M
        probe = self.probe
        ox, oy, res, H, W = self.grid._scalars()
        clear = self.grid._list("clearance")
        new, long_moves = [], []
        get_pos = sim.get_agent_position
        for i, (x, y) in enumerate(xy):
            nx, ny = get_pos(i).to_tuple()
            fx = (nx - ox) / res
            fy = (ny - oy) / res
            if 0.0 <= fx < W and 0.0 <= fy < H:          # lower bound from the cell centre
                c, r = int(fx), int(fy)
                near = clear[r * W + c] - hypot(fx - c - 0.5, fy - r - 0.5) * res < r_ok
            else:
                near = True
            if near and probe.min_dist(nx, ny) < r_ok:
                nx, ny = x, y
                sim.set_agent_position(i, (x, y))
                sim.set_agent_velocity(i, (0.0, 0.0))
            elif hypot(nx - x, ny - y) >= 2 * r_ok:
                long_moves.append(i)
            new.append([nx, ny])
        if long_moves:
            cross = G.segments_cross(np.array([xy[i] for i in long_moves]),
                                     np.array([new[i] for i in long_moves]), self.walls)
            for i in np.asarray(long_moves)[cross].tolist():
                new[i] = list(xy[i])
                sim.set_agent_position(i, tuple(xy[i]))
                sim.set_agent_velocity(i, (0.0, 0.0))
        if self.clearance_m > 0:
            self._stop_short(xy, new, float(robot_xy[0]), float(robot_xy[1]))
        self._prev_xy = xy
        self._xy = xy = new
        self.pos = pos = np.array(new, np.float64)      # a fresh array every step
        anchor = self._anchor
        for i, (x, y) in enumerate(xy):
            ax, ay = anchor[i]
            if hypot(x - ax, y - ay) > 0.3:
                anchor[i] = [x, y]
                stuck[i] = 0
            else:
                stuck[i] += 1
        if max(stuck) >= self.cfg.stuck_steps:
            for i in range(n):
                if stuck[i] == self.cfg.stuck_steps:
                    self._replan(i)
            for i in range(n):
                if stuck[i] >= 3 * self.cfg.stuck_steps:
                    self._new_goal(i)
                    stuck[i] = 0
                    anchor[i] = list(xy[i])
        return pos
