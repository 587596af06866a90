"""Goal images -> a position goal on the map: what Social-WM+ plans toward on image goals (ours).

`GoalLocaliser.locate` predicts the depth row of each goal image (`model.DepthFromRGB`) and places it on the
scene's walls-only map (`matcher.WallMatcher`): with a topological memory (image_subgoal) its node images
one after the other from the robot's start, the last one being the goal; with the final image alone
(final_image) anywhere on the map. It reads the goal images, the robot's start pose (its odometry's
origin) and the map: never the memory's node positions, the route or the goal position.
"""
from __future__ import annotations

import time

import numpy as np

from socialwm.localiser.matcher import WallMatcher


class GoalLocaliser:
    """model: the stage-04 DepthFromRGB; cfg: the LocaliserConfig of the run (matching and search; its
    architecture fields must be the checkpoint's); hfov_deg: the camera's field of view; spacing_m: the
    memory's node spacing (eval.subgoal_spacing_m)."""

    def __init__(self, model, hfov_deg: float, spacing_m: float, cfg=None):
        cfg = model.cfg if cfg is None else cfg
        for name in cfg.ARCHITECTURE:
            if getattr(cfg, name) != getattr(model.cfg, name):
                raise ValueError(f"localiser.{name} is {getattr(cfg, name)!r} but the checkpoint's is "
                                 f"{getattr(model.cfg, name)!r}: rerun stage 04 (make train_cvae)")
        self.model, self.cfg, self.hfov_deg, self.spacing_m = model, cfg, float(hfov_deg), float(spacing_m)

    def locate(self, walls, grid, start_pose, final_image: np.ndarray, node_images: np.ndarray | None = None
               ) -> dict:
        """walls (S, 2, 2) and grid (NavGrid) of the scene; start_pose (3,); final_image (H, W, 3) uint8;
        node_images (N, H, W, 3) uint8, node 0 at the start, or None ->
        {"goal_xy" (2,) the best, "goals" (k, 2) up to `cfg.hypotheses` distinct ones (at least 0.3 m apart), best
        first: the last nodes of the best chains, or the best distinct places of the final image; "poses" (n, 3)
        the best chain's views (or the final image's pose), "scores" (n,), "seconds"}."""
        t0 = time.perf_counter()
        matcher = WallMatcher(walls, grid, self.cfg, self.hfov_deg)
        if node_images is not None and len(node_images) > 1:
            poses, scores = matcher.localise_route(self.model.predict(node_images), start_pose[:2], self.spacing_m)
            ends = [c[-1, :2] for c in matcher.chains]
        else:
            depth = self.model.predict(final_image[None])[0]
            found = matcher.goal_hypotheses(depth, self.cfg.hypotheses)
            poses, scores = found[:1], matcher.score(found[:1], depth)
            ends = list(found[:, :2])
        goals = []
        for xy in ends:                                        # distinct, best first
            if all(np.hypot(*(xy - g)) >= 0.3 for g in goals):
                goals.append(np.asarray(xy, np.float64))
        goals = np.stack(goals[:self.cfg.hypotheses])
        return {"goal_xy": goals[0].copy(), "goals": goals, "poses": poses, "scores": scores,
                "seconds": time.perf_counter() - t0}
