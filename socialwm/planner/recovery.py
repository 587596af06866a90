"""Route candidates, yield, back off and replan: the Social-WM extension row `social_wm_plus` (ours, not
the paper's).

The paper's planner waits whenever no candidate is admissible, and our pedestrians stop short of a
robot that stands still, so a robot and a pedestrian meeting in a doorway can wait for each other
until the episode times out (docs/method.md, "Social-WM+"). This module adds what the robot can do
about it from what it has (its camera through the world model, its pose and the scene's map; never
pedestrian positions):

- **Route candidates.** Every planning step also scores the chunk that follows the geodesic route on
  the map (the A* baseline's pure-pursuit controller run forward H steps from the robot's pose), at
  full and at half speed, beside the proposer's K: the CVAE's samples of the behaviour data wander
  and turn, so the robot took 14-17 steps per geodesic metre where A* takes 5. They pass the same
  imagination and the same c_safe < tau check, so a route chunk into a pedestrian is rejected.
- **Yield primitives**, selectable while backing off only: fixed chunks the behaviour data never
  holds (back off straight, back off to either side, step aside); the proposer is trained on data
  without retreats and never offers one. The camera sees 90 degrees ahead, so a retreat is blind:
  in normal planning they stay out of the choice. The world model cannot read these moves back from
  its imagination either (their c_safe is far above tau), so `yield_move = turn_and_walk` replaces
  them by the turn-then-walk pursuit of free map points beside or behind the blocked way
  (`yield_targets`, `pursuit_chunk`): turning in place and walking forward, which the behaviour data
  holds and the camera looks along.
- **A no-progress detector.** The robot's geodesic distance to its goal (on the field it follows) is
  kept per step; when it has not dropped by `min_progress_m` over the last `window_steps`, the robot is
  stuck (a pedestrian holding a doorway, no admissible candidate, or a planner circling in place).
- **What a detection triggers.** First a yield: `backoff_steps` steps whose task cost rewards moving
  away from the point where the robot got stuck (admissible candidates only; none admissible: wait),
  then `hold_steps` standing still so that whoever held the passage can pass. A second detection
  within `replan_radius_m` of an earlier one replans at route level: the map's nodes within
  `block_radius_m` of the path's point `block_ahead_m` ahead of the robot are removed and a new
  geodesic field to the goal is computed around them; the robot follows it for `detour_steps` steps
  if it exists and is at most `max_detour_m` longer.

All state is per episode (`RecoveryState`), so the batched runner serves this row like the others.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

NORMAL, BACKOFF, HOLD = 0, 1, 2           # modes, as logged per step ("recovery_mode")
N_PRIMITIVES, N_ROUTE = 5, 2              # extra chunks per step: yield primitives, route chunks (full, half)


@dataclass
class RecoveryState:
    """One episode's recovery: its mode and how long it lasts, the distance history, the points where
    it got stuck, the detour field (None = the planner's own) and until when it holds."""

    mode: int = NORMAL
    mode_until: int = 0
    dist: list = field(default_factory=list)          # geodesic distance to the goal per step [m]
    last_fire: int = 0
    stuck_xy: list = field(default_factory=list)      # (x, y) of each detection
    detour: object = None
    detour_until: int = -1
    detour_route: object = None                       # (P, 2) the detour field's path, for the route chunks
    base_route: object = None                         # (P, 2) the episode's reference route
    detections: int = 0
    replans: int = 0
    follower: object = None                           # the route follower of the route chunks
    yield_xy: list = field(default_factory=list)      # turn_and_walk: the free points it may yield to

    def detour_at(self, step: int):
        """The detour field while it holds at `step`, else None."""
        return self.detour if self.detour is not None and step < self.detour_until else None


def primitives(robot_cfg, horizon: int) -> torch.Tensor:
    """(P, H, 3) fixed yield chunks in physical units: back off straight, back off to the left and
    right, step aside to the left and right (the action bounds' extremes)."""
    back, lat = float(robot_cfg.fwd_min_m), float(robot_cfg.lat_max_m)
    steps = [(back, 0.0), (back, lat), (back, -lat), (0.0, lat), (0.0, -lat)]
    return torch.tensor([[[f, y, 0.0]] * horizon for f, y in steps], dtype=torch.float32)


def integrate_pose(pose, action) -> tuple[float, float, float]:
    """One step of the simulator's kinematics (translate along the heading, then turn)."""
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    return x + c * action[0] - s * action[1], y + s * action[0] + c * action[1], th + action[2]


YIELD_BEARINGS_DEG = (90.0, 135.0, 180.0)   # turn_and_walk's yield directions from the blocked one: beside, behind


def pursuit_chunk(pose, target, robot_cfg, horizon: int, speed: float = 1.0, align_rad: float = 0.6):
    """(H, 3) turn toward `target` (x, y) and walk to it: turning in place while the heading error exceeds
    align_rad, else forward at `speed` x fwd_max_m x cos^2(error) (never past the target), no lateral move."""
    p, out = (float(pose[0]), float(pose[1]), float(pose[2])), []
    for _ in range(horizon):
        dx, dy = float(target[0]) - p[0], float(target[1]) - p[1]
        dist = math.hypot(dx, dy)
        err = (math.atan2(dy, dx) - p[2] + math.pi) % (2 * math.pi) - math.pi
        yaw = min(max(err, -robot_cfg.yaw_max_rad), robot_cfg.yaw_max_rad)
        fwd = 0.0
        if dist > 0.05 and abs(err) < align_rad:
            fwd = min(speed * robot_cfg.fwd_max_m * math.cos(err) ** 2, dist)
        out.append((fwd, 0.0, yaw))
        p = integrate_pose(p, out[-1])
    return torch.tensor(out, dtype=torch.float32)


def path_point_ahead(field_, xy, ahead_m: float):
    """(node, (2,) point, metres walked) `ahead_m` of path ahead of `xy` along the field's shortest path, from
    the node nearest `xy` (the source, if nearer)."""
    grid = field_.grid
    node = grid.node(xy)
    walked, point = 0.0, grid.node_xy[node]
    while walked < ahead_m and node != field_.source_node and field_.pred[node] >= 0:
        nxt = int(field_.pred[node])
        walked += float(np.hypot(*(grid.node_xy[nxt] - grid.node_xy[node])))
        node, point = nxt, grid.node_xy[nxt]
    return node, point, walked


def yield_targets(field_, xy, ahead_m: float, distance_m: float, min_clearance_m: float) -> list:
    """Up to two free points `distance_m` from `xy` to step out of the way of whoever holds the path ahead:
    the way is blocked toward the path's point `ahead_m` ahead; the candidates lie at YIELD_BEARINGS_DEG to
    either side of that direction (beside first, then behind), on navigable cells with at least
    `min_clearance_m` to the walls and in line of sight of `xy` on the map; of each pair the side with more
    clearance first. [] when the path has no direction (the robot is at its source) or nothing is free."""
    from socialwm.sim.geodesic import line_of_sight

    grid = field_.grid
    xy = np.asarray(xy, np.float64)[:2]
    _, point, walked = path_point_ahead(field_, xy, ahead_m)
    u = point - xy
    if walked <= 0.0 or float(np.hypot(*u)) < 1e-6:
        return []
    base = math.atan2(u[1], u[0])
    out = []
    for bearing in YIELD_BEARINGS_DEG:
        pair = []
        for sign in ((1.0, -1.0) if bearing % 180.0 else (1.0,)):
            a = base + sign * math.radians(bearing)
            t = xy + distance_m * np.array([math.cos(a), math.sin(a)])
            cell = grid.cell(t)
            H, W = grid.shape
            inside = 0 <= (t[0] - grid.origin[0]) / grid.res_m < W and 0 <= (t[1] - grid.origin[1]) / grid.res_m < H
            clear = float(grid.clearance.reshape(-1)[cell])
            if inside and grid.node_of_cell[cell] >= 0 and clear >= min_clearance_m and line_of_sight(grid, xy, t):
                pair.append((clear, t))
        out += [t for _, t in sorted(pair, key=lambda c: -c[0])]
        if len(out) >= 2:
            break
    return out[:2]


def field_path(field_, xy, step_nodes: int = 5) -> np.ndarray:
    """(P, 2) the field's shortest path from `xy` to its source, every `step_nodes`-th node, source last."""
    grid, node, nodes = field_.grid, field_.grid.node(xy), []
    while node != field_.source_node and node >= 0 and len(nodes) < grid.node_xy.shape[0]:
        nodes.append(node)
        node = int(field_.pred[node])
    pts = [np.asarray(xy, np.float64)[:2]] + [grid.node_xy[n] for n in nodes[1::step_nodes]]
    return np.vstack(pts + [field_.source_xy[None]])


def blocked_field(field_, robot_xy, block_ahead_m: float, block_radius_m: float):
    """A geodesic field to `field_`'s source on its grid with the nodes within `block_radius_m` of the
    point `block_ahead_m` ahead of `robot_xy` along the field's shortest path removed; (field, block
    point) or (None, point) when the robot or the goal would be cut off."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    from socialwm.sim.geodesic import Field

    grid = field_.grid
    start = grid.node(robot_xy)
    _, point, _ = path_point_ahead(field_, robot_xy, block_ahead_m)
    near = np.hypot(*(grid.node_xy - point).T) < block_radius_m
    if near[start] or near[field_.source_node]:
        return None, point
    keep = sp.diags((~near).astype(np.float64))
    graph = (keep @ grid.graph @ keep).tocsr()
    graph.eliminate_zeros()
    dist, pred = dijkstra(graph, directed=True, indices=field_.source_node, return_predecessors=True)
    if not math.isfinite(float(dist[start])):
        return None, point
    return Field(grid, field_.source_xy.copy(), field_.source_node, dist, pred), point


class Recovery:
    """The detector and its responses for one policy (`RecoveryConfig`'s settings)."""

    def __init__(self, cfg, robot_cfg, horizon: int):
        self.cfg, self.robot_cfg, self.horizon = cfg, robot_cfg, int(horizon)
        self.primitives = primitives(robot_cfg, horizon)

    @property
    def n_extra(self) -> int:
        """Chunks added to the proposer's K every step (the same count for every episode and mode)."""
        return N_PRIMITIVES * bool(self.cfg.primitives) + N_ROUTE * bool(self.cfg.route_candidates)

    def start(self, ctx) -> RecoveryState:
        from socialwm.baselines.route_follower import RouteFollower

        rs = RecoveryState()
        if self.cfg.route_candidates:
            rs.base_route = np.asarray(ctx.route, np.float64).reshape(-1, 2)
            rs.follower = RouteFollower(self.robot_cfg)
        return rs

    def route_chunks(self, rs: RecoveryState, step: int, pose, goal_xy) -> torch.Tensor:
        """(N_ROUTE, H, 3): the route follower's next H actions from `pose` (kinematically integrated),
        at full speed and with the translation halved."""
        import copy

        route = rs.base_route if rs.detour_at(step) is None else rs.detour_route   # a new route restarts the follower
        info = {"robot_pose": np.asarray(pose, np.float64), "route": route, "goal": goal_xy}
        actions = [np.asarray(rs.follower.act(info), np.float64)]  # advances the follower along its route
        ghost, p = copy.deepcopy(rs.follower), integrate_pose(pose, actions[0])
        for _ in range(self.horizon - 1):
            actions.append(np.asarray(ghost.act({**info, "robot_pose": np.asarray(p)}), np.float64))
            p = integrate_pose(p, actions[-1])
        full = torch.tensor(np.stack(actions), dtype=torch.float32)
        half = full.clone()
        half[:, :2] *= 0.5
        return torch.stack([full, half])

    def extra_chunks(self, rs: RecoveryState, step: int, pose, goal_xy) -> torch.Tensor:
        """(n_extra, H, 3): the yield primitives, then the route chunks (as configured)."""
        parts = [self.yield_chunks(rs, pose)] if self.cfg.primitives else []
        if self.cfg.route_candidates:
            parts.append(self.route_chunks(rs, step, pose, goal_xy))
        return torch.cat(parts) if parts else torch.zeros(0, self.horizon, 3)

    def yield_chunks(self, rs: RecoveryState, pose) -> torch.Tensor:
        """(N_PRIMITIVES, H, 3): the fixed primitives, or (turn_and_walk, while backing off) the walk to each
        yield target at full and half speed, padded with standing still."""
        if self.cfg.yield_move == "primitives":
            return self.primitives
        out = torch.zeros(N_PRIMITIVES, self.horizon, 3)
        if rs.mode == BACKOFF:
            for j, t in enumerate(rs.yield_xy[:2]):
                for m, speed in enumerate((1.0, 0.5)):
                    out[2 * j + m] = pursuit_chunk(pose, t, self.robot_cfg, self.horizon, speed)
        return out

    def selectable(self, rs: RecoveryState, k: int) -> torch.Tensor:
        """(k + n_extra,) bool: which candidates the choice may take in the current mode: the proposer's
        always, the route chunks while planning normally, the yield primitives while backing off."""
        prim = torch.full((N_PRIMITIVES * bool(self.cfg.primitives),), rs.mode == BACKOFF)
        route = torch.full((N_ROUTE * bool(self.cfg.route_candidates),), rs.mode != BACKOFF)
        return torch.cat([torch.ones(k, dtype=torch.bool), prim, route])

    def field(self, rs: RecoveryState, step: int, default):
        """The position field the robot follows now: the detour while it holds, else `default`."""
        detour = rs.detour_at(step)
        return default if detour is None else detour

    def backoff_cost(self, rs: RecoveryState, pose, chunks: torch.Tensor) -> torch.Tensor:
        """(K,): minus the distance [m] of each chunk's end from the last point where the robot got stuck."""
        from socialwm.kinematics import integrate_chunk

        end = integrate_chunk(chunks, torch.as_tensor(pose, dtype=chunks.dtype))[:, -1, :2]
        if self.cfg.yield_move == "turn_and_walk":
            if not rs.yield_xy:                                       # nowhere to go: stand
                return (chunks[:, :, :2].abs().sum(dim=(1, 2)) > 0).to(chunks.dtype)
            targets = torch.as_tensor(np.stack(rs.yield_xy), dtype=chunks.dtype)
            return (end[:, None, :] - targets[None]).norm(dim=-1).min(dim=1).values
        stuck = torch.as_tensor(rs.stuck_xy[-1], dtype=chunks.dtype)
        return -(end - stuck).norm(dim=-1)

    def update(self, rs: RecoveryState, step: int, pose, goal_field) -> None:
        """After the action of `step` was chosen from `pose`: record the distance to the goal on the field
        the robot follows, and on a detection switch to BACKOFF (and maybe replan); advance the modes."""
        cfg, xy = self.cfg, np.asarray(pose, np.float64)[:2]
        active = self.field(rs, step, goal_field)
        if rs.detour is not None and step >= rs.detour_until:
            rs.detour, rs.dist, rs.last_fire = None, [], step       # back on the planner's field: a new window
        rs.dist.append(active.distance(xy) if active is not None else float("nan"))
        if rs.mode == BACKOFF and any(math.hypot(xy[0] - t[0], xy[1] - t[1]) < 0.1 for t in rs.yield_xy):
            rs.mode_until = step + 1                                  # arrived where it yields: hold now
        if rs.mode != NORMAL and step + 1 >= rs.mode_until:
            if rs.mode == BACKOFF and cfg.hold_steps > 0:
                rs.mode, rs.mode_until = HOLD, step + 1 + cfg.hold_steps
            else:
                rs.mode = NORMAL
                rs.dist, rs.last_fire = rs.dist[-1:], step            # the window restarts after a yield
            return
        if rs.mode != NORMAL or len(rs.dist) <= cfg.window_steps or step - rs.last_fire < cfg.window_steps:
            return
        progress = rs.dist[-1 - cfg.window_steps] - rs.dist[-1]
        if not (progress < cfg.min_progress_m):                      # NaN (no field): never fires
            return
        rs.detections += 1
        repeat = any(math.hypot(xy[0] - p[0], xy[1] - p[1]) < cfg.replan_radius_m for p in rs.stuck_xy)
        rs.stuck_xy.append((float(xy[0]), float(xy[1])))
        rs.last_fire = step
        if repeat and cfg.replan and active is not None:
            detour, _ = blocked_field(active, xy, cfg.block_ahead_m, cfg.block_radius_m)
            if detour is not None and detour.distance(xy) <= active.distance(xy) + cfg.max_detour_m:
                rs.detour, rs.detour_until, rs.replans = detour, step + 1 + cfg.detour_steps, rs.replans + 1
                rs.detour_route = field_path(detour, xy)
                rs.dist = [detour.distance(xy)]
        if cfg.backoff_steps > 0:
            rs.mode, rs.mode_until = BACKOFF, step + 1 + cfg.backoff_steps
            if cfg.yield_move == "turn_and_walk":                    # no field: nowhere to yield to, it stands
                rs.yield_xy = [] if active is None else yield_targets(
                    active, xy, cfg.block_ahead_m, cfg.yield_distance_m, self.robot_cfg.radius_m + 0.1)
        elif cfg.hold_steps > 0:
            rs.mode, rs.mode_until = HOLD, step + 1 + cfg.hold_steps
