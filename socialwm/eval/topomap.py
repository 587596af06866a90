"""Topological memory along the reference route (paper section 3: subgoals).

Nodes sit every `spacing_m` of arc length along the route (node 0 is the start), and the final
goal is always the last node; a regular node closer than `spacing_m / 4` of arc length to the
goal is dropped so the last gap is in [spacing/4, 5/4 spacing). Each node's yaw is the route
direction there (the segment leaving the node; the goal: the last segment's direction).

Subgoal selection, as the paper says: identify the robot's current node, then the next node
along the route is the immediate subgoal. The current node is the nearest node (Euclidean) among
the nodes from the current one to `max_jump_nodes` ahead, and progress never goes backward: a
robot that steps back (dodging a pedestrian) keeps its subgoal ahead of it, and the bounded jump
keeps it from skipping a stretch of a U-shaped route that passes near a later node. The memory
therefore has per-episode state: call `reset()` (or build it anew) before each episode.

`render_node_images` and `render_goal_image` give the image memory: each node's camera view,
rendered beforehand without pedestrians.
"""
from __future__ import annotations

import math

import numpy as np

from socialwm.io import jpeg_round_trip


class TopologicalMemory:
    """node_poses (N, 3): x_m, y_m, yaw_rad of each node; arc_m (N,): node arc length [m] from
    the route start; the last node is the goal."""

    def __init__(self, node_poses: np.ndarray, arc_m: np.ndarray, spacing_m: float,
                 max_jump_nodes: int = 2):
        self.node_poses = np.asarray(node_poses, np.float64).reshape(-1, 3)
        self.arc_m = np.asarray(arc_m, np.float64).reshape(-1)
        if len(self.node_poses) == 0 or len(self.arc_m) != len(self.node_poses):
            raise ValueError("a topological memory needs at least one node, with one arc each")
        self.spacing_m = float(spacing_m)
        self.max_jump_nodes = int(max_jump_nodes)
        self.reset()

    @classmethod
    def from_route(cls, route: np.ndarray, spacing_m: float, max_jump_nodes: int = 2
                   ) -> "TopologicalMemory":
        """route (P, 2) waypoints from start to goal [m]; spacing_m > 0 node spacing along it."""
        route = np.asarray(route, np.float64).reshape(-1, 2)
        if len(route) == 0 or not np.all(np.isfinite(route)):
            raise ValueError(f"route must be a non-empty finite (P, 2) array, got {route.shape}")
        if not (math.isfinite(spacing_m) and spacing_m > 0):
            raise ValueError(f"spacing_m must be a finite number > 0, got {spacing_m!r}")
        step = np.hypot(*np.diff(route, axis=0).T)
        pts = route[np.concatenate([[True], step > 1e-9])]    # drop repeated waypoints
        if len(pts) < 2:                                      # start on the goal: one node
            return cls(np.array([[route[-1, 0], route[-1, 1], 0.0]]), np.zeros(1), spacing_m,
                       max_jump_nodes)
        start, seg = pts[:-1], np.diff(pts, axis=0)           # (S, 2) segment starts, vectors
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])     # (S+1,)
        length = float(cum[-1])
        arcs = np.arange(0.0, length - 0.25 * spacing_m, spacing_m)
        i = np.clip(np.searchsorted(cum, arcs, side="right") - 1, 0, len(seg) - 1)
        t = (arcs - cum[i]) / seg_len[i]
        xy = start[i] + t[:, None] * seg[i]
        yaw = np.arctan2(seg[i, 1], seg[i, 0])
        goal = route[-1]
        last_yaw = math.atan2(seg[-1, 1], seg[-1, 0])
        poses = np.vstack([np.column_stack([xy, yaw]), [[goal[0], goal[1], last_yaw]]])
        return cls(poses, np.append(arcs, length), spacing_m, max_jump_nodes)

    def __len__(self) -> int:
        return len(self.node_poses)

    @property
    def node_xy(self) -> np.ndarray:
        """(N, 2) node positions [m]."""
        return self.node_poses[:, :2]

    @property
    def goal_xy(self) -> np.ndarray:
        """(2,) the last node: the final goal [m]."""
        return self.node_poses[-1, :2].copy()

    def reset(self) -> None:
        """Forget the progress: the robot is back at node 0."""
        self.current = 0

    def current_node(self, xy) -> int:
        """Index of the robot's current node for its position xy (2,) [m]: the nearest of nodes
        current .. current + max_jump_nodes; never smaller than on the previous call."""
        lo = self.current
        hi = min(lo + self.max_jump_nodes + 1, len(self.node_poses))
        d = np.hypot(self.node_poses[lo:hi, 0] - float(xy[0]), self.node_poses[lo:hi, 1] - float(xy[1]))
        self.current = lo + int(np.argmin(d))
        return self.current

    def subgoal(self, xy) -> tuple[int, np.ndarray]:
        """(index, (2,) xy [m]) of the node after the robot's current node (updates progress);
        the last node (the goal) stays the subgoal once reached."""
        k = min(self.current_node(xy) + 1, len(self.node_poses) - 1)
        return k, self.node_poses[k, :2].copy()


def render_views(poses: np.ndarray, scene, cam_cfg, family: str | None = None, jpeg_quality: int | None = None
                 ) -> np.ndarray:
    """(P, H, W, 3) uint8: the camera view at each pose (P, 3) in `scene`, no pedestrians, with the scene's
    appearance; family: the floor / ceiling style (default the scene's); jpeg_quality: round-trip each view
    through JPEG at that quality, as the collected frames were (None = raw)."""
    from socialwm.sim.render import EgoRenderer
    from socialwm.sim.scene import scene_appearance

    renderer = EgoRenderer(cam_cfg)
    appearance = scene_appearance(scene)   # a distinct home's look (sim.appearance), None for uniform
    style = scene.family if family is None else family
    no_humans, no_rgb = np.zeros((0, 2)), np.zeros((0, 3), np.uint8)
    out = np.empty((len(poses), cam_cfg.height, cam_cfg.width, 3), np.uint8)
    for k, pose in enumerate(poses):
        rgb, _ = renderer.render(scene.walls, scene.wall_texture, scene.wall_rgb, pose,
                                 no_humans, no_rgb, style, appearance=appearance)
        out[k] = rgb
    if jpeg_quality is not None:
        for k in range(len(out)):
            out[k] = jpeg_round_trip(out[k], jpeg_quality)
    return out


def render_node_images(memory: TopologicalMemory, scene, cam_cfg, family: str | None = None
                       ) -> np.ndarray:
    """(N, H, W, 3) uint8: the camera view at each node, facing along the route, no pedestrians.
    scene: a socialwm.sim.scene.Scene; cam_cfg: CameraConfig; family: the floor / ceiling style
    ('home' | 'transfer'), default the scene's family."""
    return render_views(memory.node_poses, scene, cam_cfg, family)


def render_goal_image(memory: TopologicalMemory, scene, cam_cfg, family: str | None = None
                      ) -> np.ndarray:
    """(H, W, 3) uint8: the view at the final goal facing along the last route segment."""
    return render_views(memory.node_poses[-1:], scene, cam_cfg, family)[0]
