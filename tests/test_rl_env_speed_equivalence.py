"""The training env's fast paths give exactly what the plain computations they replace give: the split-axis
point-to-wall distance, the wall probe's cell lists found a block at a time, the humans' path points from the
concatenated routes, the info-free core step, Falcon's reward without its empty terms and the observation
written in place."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from socialwm.config import load_params
from socialwm.rl import rewards as R
from socialwm.rl.env import FUTURE_PENALTY_POINTS, ObsBuilder, _path_points, action_table, pointgoal
from socialwm.sim import geodesic as G
from socialwm.sim.env import SocialNavCore
from socialwm.sim.scene import make_scene

ROOT = Path(__file__).resolve().parent.parent


def _segment_distance_ref(points, walls):
    """The broadcast formula over a length-2 last axis (the reference)."""
    a = walls[None, :, 0, :]
    ab = walls[None, :, 1, :] - a
    ap = points[:, None, :] - a
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.sqrt((d * d).sum(-1))


def test_point_segment_distance_is_the_broadcast_formula_bit_for_bit():
    rng = np.random.default_rng(0)
    for k in range(60):
        walls = np.round(rng.normal(0, 3, (int(rng.integers(1, 30)), 2, 2)), k % 3)   # coincident points too
        walls[: len(walls) // 3, 1] = walls[: len(walls) // 3, 0]                     # zero-length walls
        pts = np.round(rng.normal(0, 3, (int(rng.integers(1, 40)), 2)), k % 3)
        j = rng.integers(0, len(walls), len(pts))
        on = walls[j, 0] + rng.choice([0.0, 0.5, 1.0], len(pts))[:, None] * (walls[j, 1] - walls[j, 0])
        for p in (pts, on):                                                            # on walls and ends
            assert np.array_equal(G.point_segment_distance(p, walls), _segment_distance_ref(p, walls))
    assert G.point_segment_distance(np.zeros((0, 2)), walls).shape == (0, len(walls))


def test_wall_probe_cells_are_the_per_cell_search():
    scene = make_scene("home", "train", 1)
    grid = G.get_grid(scene, 0.25, 0.1)
    probe = G.WallProbe(scene.walls, grid)
    walls = np.asarray(scene.walls, np.float64)
    H, W = grid.shape
    rng = np.random.default_rng(1)
    for cell in rng.integers(0, H * W, 400).tolist() + [0, H * W - 1]:
        r, c = divmod(cell, W)
        centre = np.array([[grid.origin[0] + (c + 0.5) * 0.1, grid.origin[1] + (r + 0.5) * 0.1]])
        near = np.flatnonzero(_segment_distance_ref(centre, walls)[0] < probe._cell_reach).tolist()
        assert [seg[-1] for seg in probe._cells[cell]] == near
        assert all(seg[:-1] == probe._segs[seg[-1]] for seg in probe._cells[cell])
    empty = G.WallProbe(np.zeros((0, 2, 2)), grid)
    assert empty.nearest(*grid.node_xy[0]) == (float("inf"), -1)


def _path_points_ref(starts, routes, first, steps_m, n_points):
    """Each human's polyline [start, *route[first:]] cut into pieces and padded one by one (the reference)."""
    pieces, lens = [], []
    for i, r in enumerate(routes):
        pieces += (starts[i:i + 1], r[first[i]:])
        lens.append(len(r[first[i]:]) + 1)
    flat, lens = np.concatenate(pieces), np.array(lens)
    width = max(2, int(lens.max()))
    poly = flat[(np.cumsum(lens) - lens)[:, None] + np.minimum(np.arange(width), lens[:, None] - 1)]
    seg = poly[:, 1:] - poly[:, :-1]
    length = np.hypot(seg[..., 0], seg[..., 1])
    end_arc = np.cumsum(length, axis=1)
    arc = steps_m[:, None] * np.arange(1, n_points + 1)
    k = (end_arc[:, None, :] < arc[:, :, None]).sum(axis=2)
    on = np.minimum(k, width - 2)
    rows = np.arange(len(starts))[:, None]
    seg_len = length[rows, on]
    frac = np.divide(arc - (end_arc[rows, on] - seg_len), seg_len, out=np.zeros_like(arc), where=seg_len > 0)
    pts = poly[rows, on] + seg[rows, on] * frac[..., None]
    beyond = k >= width - 1
    pts[beyond] = np.broadcast_to(poly[:, -1:], pts.shape)[beyond]
    return pts


def test_path_points_are_the_per_human_polylines():
    rng = np.random.default_rng(2)
    for _ in range(40):
        n = int(rng.integers(1, 12))
        routes = [rng.normal(0, 2, (int(rng.integers(0, 6)), 2)) for _ in range(n)]
        first = [int(rng.integers(0, len(r) + 1)) for r in routes]                 # at the end: nothing ahead
        starts, steps_m = rng.normal(0, 2, (n, 2)), rng.uniform(0.0, 0.6, n)
        for points in (FUTURE_PENALTY_POINTS, 8):
            assert np.array_equal(_path_points(starts, routes, first, steps_m, points),
                                  _path_points_ref(starts, routes, first, steps_m, points))


def test_step_outcome_moves_the_core_as_step_does():
    params = load_params(ROOT / "params.yaml", "test")
    cores = [SocialNavCore(params["sim"], mode=mode) for mode in ("eval", "eval", "collect", "collect")]
    for core in cores:
        core.reset(np.random.default_rng(3), scene_index=0)
    table = [tuple(row) for row in action_table(params["sim"].robot).tolist()]
    actions = np.random.default_rng(4).integers(0, 4, 60).tolist()
    for a in actions:
        for full, lean in (cores[:2], cores[2:]):
            info, _, term, trunc = full.step(table[a])
            goal_dist, success, collision, contact, term2, trunc2 = lean.step_outcome(table[a])
            assert (success, collision, contact, term2, trunc2) == (info["success"], info["collision"],
                                                                    info["wall_contact"], term, trunc)
            x, y = info["robot_pose"][:2]
            assert goal_dist == math.hypot(x - full.goal[0], y - full.goal[1])
            assert lean.geodesic == full.geodesic and lean.steps == full.steps
            assert np.array_equal(lean.physics.pose, full.physics.pose)
            assert np.array_equal(lean.humans, full.humans) and lean.robot_vel == full.robot_vel
            if term or trunc:
                for core in (full, lean):
                    core.reset(np.random.default_rng(5), scene_index=0)


def _falcon_ref(ev):
    r = R.FALCON_SLACK + R.FALCON_DISTANCE * R.geodesic_decrease(ev) + R.FALCON_SUCCESS * ev.success
    if ev.goal_dist > R.FALCON_GOAL_FAR_M:
        if ev.human_dists is not None and len(ev.human_dists):
            d = np.asarray(ev.human_dists, np.float64)
            r += R.FALCON_SOCIAL * float(np.exp(-d[d < R.FALCON_SOCIAL_RADIUS_M] / 2.0).sum())
        if ev.path_hit is not None and len(ev.path_hit):
            hits = np.asarray(ev.path_hit)
            r += R.FALCON_PATH * float((1.0 / (1.0 + hits[hits >= 0])).sum())
    r += R.FALCON_COLLISION * ev.collision + R.FALCON_WALL * ev.wall_contact
    return r


@pytest.mark.parametrize("geo_prev", [0.0, -0.0, 0.3, 1e-17, float("inf")])
def test_falcon_reward_without_its_empty_terms_is_the_full_sum(geo_prev):
    rng = np.random.default_rng(6)
    for _ in range(200):
        n = int(rng.integers(0, 5))
        ev = R.StepEvent(geo_prev, float(rng.choice([0.0, 0.3, 1.2])), bool(rng.integers(2)),
                         bool(rng.integers(2)), bool(rng.integers(2)), float(rng.choice([1.0, 3.0])),
                         rng.choice([0.5, 1.9, 2.0, 5.0], n), rng.integers(-1, 5, n) * rng.integers(0, 2, n) - 1)
        assert R.falcon(ev) == _falcon_ref(ev) or (math.isnan(R.falcon(ev)) and math.isnan(_falcon_ref(ev)))


def test_observation_written_in_place_is_the_concatenation():
    cfg = load_params(ROOT / "params.yaml", "test")["rl"]
    b = ObsBuilder(cfg)
    rng = np.random.default_rng(7)
    b.reset(rng.random(cfg.depth_rays).astype(np.float32))
    b.push(rng.random(cfg.depth_rays).astype(np.float32), 2)
    pose, goal = rng.normal(0, 3, 3), rng.normal(0, 3, 2)
    ref = np.concatenate([b.stack.reshape(-1), pointgoal(pose, goal, cfg.depth_max_m), np.array([3], np.float32)])
    out = np.full(len(ref), np.nan, np.float32)
    b.write(out, pose, goal)
    assert np.array_equal(out, ref) and np.array_equal(b.vector(pose, goal), ref) and out.dtype == np.float32
