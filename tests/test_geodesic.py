"""Geodesic grids and routes: distances are metric, routes are near-shortest and collision-free."""
import numpy as np
import pytest

from socialwm.sim import geodesic as G
from socialwm.sim.floorplan import boxes_to_segments
from socialwm.sim.scene import make_scene


class _Room:
    """An empty 8 x 6 m room, optionally with a wall across it that has one 1 m door."""

    def __init__(self, divider=False):
        t = 0.1
        boxes = [(-t, -t, 8 + t, 0, 0, (200, 200, 200)), (-t, 6, 8 + t, 6 + t, 0, (200, 200, 200)),
                 (-t, 0, 0, 6, 0, (200, 200, 200)), (8, 0, 8 + t, 6, 0, (200, 200, 200))]
        if divider:   # wall at x = 4 with a door at y in [4.5, 5.5]
            boxes += [(3.95, 0, 4.05, 4.5, 0, (1, 1, 1)), (3.95, 5.5, 4.05, 6, 0, (1, 1, 1))]
        self.walls, _, _, self.polygons = boxes_to_segments(boxes)
        self.bounds = (-t, -t, 8 + t, 6 + t)
        self.grid = G.build_grid(self.walls, self.polygons, self.bounds, 0.25, 0.1)


def test_geodesic_at_least_euclidean_and_close_in_empty_room():
    room = _Room()
    rng = np.random.default_rng(0)
    f = G.distance_field(room.grid, np.array([1.0, 1.0]))
    for _ in range(50):
        p = G.sample_point(room.grid, rng)
        euclid = np.hypot(*(p - f.source_xy))
        geo = f.distance(p)
        assert geo >= euclid - 1e-9
        assert geo <= 1.04 * euclid + 0.15
        wp, length = G.route(f, p)
        assert euclid - 1e-9 <= length <= euclid + 0.05    # string pulling: a straight line


def test_route_through_a_door_is_near_the_true_shortest_path():
    room = _Room(divider=True)
    a, b = np.array([2.0, 1.0]), np.array([6.0, 1.0])
    f = G.distance_field(room.grid, b)
    wp, length = G.route(f, a)
    # true shortest path for a 0.25 m disc: around the door jamb corners (x=3.95/4.05, y=4.5)
    c1, c2 = np.array([3.95 - 0.25 * 0.7, 4.5 + 0.25 * 0.7]), np.array([4.05 + 0.25 * 0.7, 4.5 + 0.25 * 0.7])
    lower = np.hypot(*(c1 - a)) + np.hypot(*(c2 - c1)) + np.hypot(*(b - c2)) - 0.3
    assert lower < length < lower + 0.8
    assert f.distance(a) >= length - 0.05           # grid metric never shorter than the route
    # the route is collision-free: every point of it keeps the robot radius from the walls
    pts = np.concatenate([np.linspace(p, q, 50) for p, q in zip(wp[:-1], wp[1:])])
    assert G.min_wall_distance(pts, room.walls).min() >= 0.25 - 0.08
    assert G.segments_cross(wp[:-1], wp[1:], room.walls).sum() == 0


def test_disconnected_cells_are_not_navigable():
    room = _Room(divider=True)
    g = room.grid
    # the door is 1 m, the robot 0.5 m: both halves are one component
    assert g.free[g.cell(np.array([2.0, 1.0])) // g.shape[1], g.cell(np.array([2.0, 1.0])) % g.shape[1]]
    assert g.free[g.cell(np.array([6.0, 1.0])) // g.shape[1], g.cell(np.array([6.0, 1.0])) % g.shape[1]]
    # a 1.2 m-radius disc does not fit through the door: the largest component is one half
    g2 = G.build_grid(room.walls, room.polygons, room.bounds, 0.6, 0.1)
    f = G.distance_field(g2, g2.node_xy[0])
    assert np.isfinite(f.dist).all()
    assert (g2.node_xy[:, 0] < 4).all() or (g2.node_xy[:, 0] > 4).all()


@pytest.mark.parametrize("family", ["home", "transfer"])
def test_sampled_start_goal_respects_geodesic_bounds(family):
    scene = make_scene(family, "train", 3)
    g = G.get_grid(scene, 0.25, 0.1)
    rng = np.random.default_rng(1)
    for _ in range(5):
        start, goal, f = G.sample_start_goal(g, rng, 3.0, 12.0, min_clearance_m=0.35)
        assert 3.0 <= f.distance(start) <= 12.0
        assert G.min_wall_distance(np.stack([start, goal]), scene.walls).min() >= 0.35 - 1e-6
        wp, length = G.route(f, start)
        assert np.hypot(*(start - goal)) - 1e-9 <= length <= f.distance(start) + 0.05


def test_grid_is_cached_on_the_scene():
    scene = make_scene("home", "val", 1)
    assert G.get_grid(scene, 0.25, 0.1) is G.get_grid(scene, 0.25, 0.1)


def test_fast_paths_match_the_reference_computations():
    """visible_from's coarse-then-full test, the WallProbe and the scalar grid lookups give
    exactly what the plain vectorised formulas give."""
    scene = make_scene("home", "train", 2)
    g = G.get_grid(scene, 0.33, 0.1)
    rng = np.random.default_rng(0)
    probe = G.WallProbe(scene.walls, g, reach_m=0.4)
    for _ in range(40):
        a = g.node_xy[rng.integers(len(g.node_xy))] + rng.normal(0, 0.03, 2)
        T = g.node_xy[rng.integers(len(g.node_xy), size=int(rng.integers(1, 60)))]
        d = T - a
        n = max(int(np.ceil(np.hypot(*d.T).max() / 0.05)) + 1, 2)
        pts = a + np.linspace(0, 1, n)[None, :, None] * d[:, None, :]
        for comp in (False, True):
            ref = g.is_free(pts.reshape(-1, 2), comp).reshape(len(T), n).all(1)
            np.testing.assert_array_equal(G.visible_from(g, a, T, comp), ref)
    P = rng.uniform(scene.bounds[:2], scene.bounds[2:], (400, 2))
    exact = G.min_wall_distance(P, scene.walls)
    fast = np.array([probe.min_dist(x, y) for x, y in P])
    near = exact < 0.4
    np.testing.assert_array_equal(fast[near], exact[near])
    assert (fast[~near] >= 0.4).all()
    full = G.point_segment_distance(P, scene.walls)
    nearest = [probe.nearest(x, y) for x, y in P]
    np.testing.assert_array_equal([d for d, _ in nearest], fast)
    assert [k for (_, k), m in zip(nearest, near) if m] == full.argmin(1)[near].tolist()
    np.testing.assert_allclose([g.clearance_lb_xy(x, y) for x, y in P],
                               g.clearance_lower_bound(P), atol=1e-12)
    assert (g.clearance_lower_bound(P) <= exact + 1e-9).all()
    f = G.distance_field(g, g.node_xy[0])
    assert [g.node_xy_fast(x, y) for x, y in P] == [g.node(p) for p in P]
    assert all(np.isfinite(f.distance(p)) for p in P[:20])
