"""Navigation grids, geodesic distance fields and shortest routes on wall-segment maps.

A NavGrid is built once per (scene, radius, resolution) and cached on the scene:
  clearance   exact distance (m) from each cell centre to the nearest wall segment
  free        clearance >= radius and outside every box, restricted to the largest
              8-connected component (the navigable area)
  graph       16-connected grid graph over free cells (knight moves: metric error < 3 %)
A distance field is one Dijkstra from a source point; routes are the field's shortest path,
string-pulled by line of sight, so their length is close to the true shortest path (SPL's l).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import field as _dc_field

import numpy as np
import scipy.ndimage as ndi
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

# (dy, dx) half of the 16-neighbourhood; each edge also needs the cells it passes through free
_MOVES = [((0, 1), []), ((1, 0), []), ((1, 1), [(0, 1), (1, 0)]), ((1, -1), [(0, -1), (1, 0)]),
          ((1, 2), [(0, 1), (1, 1)]), ((2, 1), [(1, 0), (1, 1)]),
          ((1, -2), [(0, -1), (1, -1)]), ((2, -1), [(1, 0), (1, -1)])]


def point_segment_distance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """points (N,2), walls (S,2,2) -> (N,S) Euclidean distances in metres. The x and y parts are kept
    apart (a length-2 innermost axis is slow in numpy); each sum of two products is the x term plus the y
    term, as a sum over that axis gives it."""
    px, py = points[:, 0:1], points[:, 1:2]                   # (N, 1)
    ax, ay = walls[:, 0, 0], walls[:, 0, 1]                   # (S,)
    abx, aby = walls[:, 1, 0] - ax, walls[:, 1, 1] - ay
    apx, apy = px - ax, py - ay                               # (N, S)
    denom = np.maximum(abx * abx + aby * aby, 1e-12)
    t = np.clip((apx * abx + apy * aby) / denom, 0.0, 1.0)
    dx = apx - t * abx
    dy = apy - t * aby
    return np.sqrt(dx * dx + dy * dy)


def min_wall_distance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """points (N,2) -> (N,) distance to the nearest wall segment."""
    return point_segment_distance(np.atleast_2d(points), walls).min(axis=1)


def segments_cross(p0: np.ndarray, p1: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Whether each motion segment p0[i]->p1[i] (N,2) properly crosses any wall: (N,) bool."""
    a, b = walls[None, :, 0, :], walls[None, :, 1, :]
    p, q = p0[:, None, :], p1[:, None, :]

    def orient(u, v, w):
        return (v[..., 0] - u[..., 0]) * (w[..., 1] - u[..., 1]) - \
               (v[..., 1] - u[..., 1]) * (w[..., 0] - u[..., 0])
    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a), orient(p, q, b)
    return ((d1 * d2 < 0) & (d3 * d4 < 0)).any(axis=1)


def clearance_map(walls, polygons, bounds, res_m, cap_m: float = 1.0):
    """Exact wall clearance (H,W) float32 at cell centres (capped at cap_m), an inside-a-box
    mask (H,W) and the grid origin. Each segment only updates cells within cap_m of it."""
    x0, y0, x1, y1 = bounds
    W = int(np.ceil((x1 - x0) / res_m))
    H = int(np.ceil((y1 - y0) / res_m))
    clear = np.full((H, W), cap_m, np.float64)
    for seg in walls:
        lo = np.minimum(seg[0], seg[1]) - cap_m
        hi = np.maximum(seg[0], seg[1]) + cap_m
        c0, c1 = max(int((lo[0] - x0) / res_m), 0), min(int((hi[0] - x0) / res_m) + 1, W)
        r0, r1 = max(int((lo[1] - y0) / res_m), 0), min(int((hi[1] - y0) / res_m) + 1, H)
        if c0 >= c1 or r0 >= r1:
            continue
        xs = x0 + (np.arange(c0, c1) + 0.5) * res_m
        ys = y0 + (np.arange(r0, r1) + 0.5) * res_m
        P = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
        d = point_segment_distance(P, seg[None])[:, 0].reshape(r1 - r0, c1 - c0)
        np.minimum(clear[r0:r1, c0:c1], d, out=clear[r0:r1, c0:c1])
    inside = np.zeros((H, W), bool)
    for poly in polygons:
        lo, hi = poly.min(0), poly.max(0)
        c0, c1 = int(np.ceil((lo[0] - x0) / res_m - 0.5)), int(np.floor((hi[0] - x0) / res_m - 0.5))
        r0, r1 = int(np.ceil((lo[1] - y0) / res_m - 0.5)), int(np.floor((hi[1] - y0) / res_m - 0.5))
        inside[max(r0, 0):max(r1 + 1, 0), max(c0, 0):max(c1 + 1, 0)] = True
    return clear.astype(np.float32), inside, (x0, y0)


@dataclass
class NavGrid:
    res_m: float
    radius_m: float
    origin: np.ndarray          # (2,) world xy of the grid corner
    shape: tuple                # (H, W)
    clearance: np.ndarray       # (H, W) float32 m
    free_any: np.ndarray        # (H, W) clearance >= radius, outside boxes (any component)
    free: np.ndarray            # (H, W) navigable: largest component of free_any
    node_of_cell: np.ndarray    # (H*W,) int64, -1 off the navigable area
    cell_of_node: np.ndarray    # (n,) int64
    node_xy: np.ndarray         # (n, 2) cell centres
    nearest_node: np.ndarray    # (H*W,) nearest navigable node of every cell
    graph: sp.csr_matrix        # (n, n) symmetric edge lengths in metres
    _py: dict = _dc_field(default_factory=dict, repr=False, compare=False)  # lazy caches (list views, masks)

    def cell(self, xy) -> int:
        H, W = self.shape
        c = min(max(int((xy[0] - self.origin[0]) / self.res_m), 0), W - 1)
        r = min(max(int((xy[1] - self.origin[1]) / self.res_m), 0), H - 1)
        return r * W + c

    def __getstate__(self):                 # memoryviews do not pickle: rebuilt lazily
        state = dict(self.__dict__)
        state["_py"] = {}
        return state

    def _list(self, name: str):
        """Memoryview of a per-cell / per-node array: scalar indexing gives Python numbers
        (fast lookups in the step loop, no copy). node_xy stays 2-D: view[n, 0]."""
        mv = self._py.get(name)
        if mv is None:
            arr = np.ascontiguousarray(getattr(self, name))
            mv = self._py[name] = memoryview(arr if arr.ndim == 2 and name == "node_xy"
                                             else arr.reshape(-1))
        return mv

    def _scalars(self) -> tuple:
        """(origin x, origin y, res, H, W) as Python numbers."""
        sc = self._py.get("scalars")
        if sc is None:
            sc = self._py["scalars"] = (float(self.origin[0]), float(self.origin[1]),
                                        float(self.res_m), int(self.shape[0]), int(self.shape[1]))
        return sc

    def clearance_lb_xy(self, x: float, y: float) -> float:
        """Scalar clearance_lower_bound for one point given as Python floats (same value)."""
        ox, oy, res, H, W = self._scalars()
        fc = (x - ox) / res - 0.5
        fr = (y - oy) / res - 0.5
        c = min(max(round(fc), 0), W - 1)
        r = min(max(round(fr), 0), H - 1)
        return self._list("clearance")[r * W + c] - math.hypot(fc - c, fr - r) * res

    def clearance_lower_bound(self, pts: np.ndarray) -> np.ndarray:
        """(N,) lower bound on each point's wall distance (clearance is 1-Lipschitz)."""
        H, W = self.shape
        fc = (pts[:, 0] - self.origin[0]) / self.res_m - 0.5
        fr = (pts[:, 1] - self.origin[1]) / self.res_m - 0.5
        c = np.clip(np.rint(fc).astype(np.int64), 0, W - 1)
        r = np.clip(np.rint(fr).astype(np.int64), 0, H - 1)
        off = np.hypot(fc - c, fr - r) * self.res_m
        return self.clearance[r, c] - off

    def node(self, xy) -> int:
        """Nearest navigable node of a world point."""
        return int(self.nearest_node[self.cell(xy)])

    def node_xy_fast(self, x: float, y: float) -> int:
        """node() for Python floats, via cached views."""
        ox, oy, res, H, W = self._scalars()
        c = min(max(int((x - ox) / res), 0), W - 1)
        r = min(max(int((y - oy) / res), 0), H - 1)
        return self._list("nearest_node")[r * W + c]

    def is_free(self, pts: np.ndarray, component: bool = False) -> np.ndarray:
        """pts (N,2) -> (N,) bool on the free mask (nearest cell)."""
        H, W = self.shape
        c = np.clip(((pts[:, 0] - self.origin[0]) / self.res_m).astype(np.int64), 0, W - 1)
        r = np.clip(((pts[:, 1] - self.origin[1]) / self.res_m).astype(np.int64), 0, H - 1)
        return (self.free if component else self.free_any)[r, c]


def build_grid(walls, polygons, bounds, radius_m: float, res_m: float, clearance=None) -> NavGrid:
    """Rasterise, inflate by radius_m, keep the largest component, build the grid graph."""
    clear, inside, origin = clearance if clearance is not None else \
        clearance_map(walls, polygons, bounds, res_m)
    H, W = clear.shape
    free_any = (clear >= radius_m) & ~inside
    lab, n_lab = ndi.label(free_any, structure=np.ones((3, 3), bool))
    if n_lab == 0:
        raise ValueError("scene has no navigable area for radius %.2f m" % radius_m)
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    free = lab == int(np.argmax(sizes))
    node_of_cell = np.full(H * W, -1, np.int64)
    cell_of_node = np.flatnonzero(free.ravel())
    node_of_cell[cell_of_node] = np.arange(len(cell_of_node))
    rows, cols, wts = [], [], []
    pad = np.zeros((H + 4, W + 4), bool)
    pad[2:H + 2, 2:W + 2] = free
    idx = np.full((H + 4, W + 4), -1, np.int64)
    idx[2:H + 2, 2:W + 2] = node_of_cell.reshape(H, W)
    for (dy, dx), via in _MOVES:
        ok = free & pad[2 + dy:H + 2 + dy, 2 + dx:W + 2 + dx]
        for vy, vx in via:
            ok &= pad[2 + vy:H + 2 + vy, 2 + vx:W + 2 + vx]
        a = idx[2:H + 2, 2:W + 2][ok]
        b = idx[2 + dy:H + 2 + dy, 2 + dx:W + 2 + dx][ok]
        rows += [a, b]
        cols += [b, a]
        wts += [np.full(2 * len(a), np.hypot(dy, dx) * res_m)]
    n = len(cell_of_node)
    graph = sp.csr_matrix((np.concatenate(wts), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(n, n))
    _, (ir, ic) = ndi.distance_transform_edt(~free, return_indices=True)
    nearest_node = node_of_cell[(ir * W + ic).ravel()]
    r, c = np.divmod(cell_of_node, W)
    node_xy = np.stack([origin[0] + (c + 0.5) * res_m, origin[1] + (r + 0.5) * res_m], -1)
    return NavGrid(res_m, radius_m, np.asarray(origin, np.float64), (H, W), clear, free_any,
                   free, node_of_cell, cell_of_node, node_xy, nearest_node, graph)


PROBE_BLOCK = 16            # WallProbe finds its cells' walls for a block of 16 x 16 cells at a time


class WallProbe:
    """Exact point-to-wall distances near walls, cheap far from them. Each grid cell keeps the
    wall segments that can come within `reach_m` of any point of the cell (all cells found when the
    probe is built), so min_dist(x, y) is the exact distance to the nearest wall whenever that is
    < reach_m (and some value >= reach_m otherwise). Same float operations as point_segment_distance."""

    def __init__(self, walls: np.ndarray, grid: NavGrid, reach_m: float = 0.4):
        self.walls = np.asarray(walls, np.float64).reshape(-1, 2, 2)
        self.reach_m = float(reach_m)
        self.origin = (float(grid.origin[0]), float(grid.origin[1]))
        self.res_m = float(grid.res_m)
        self.shape = tuple(grid.shape)
        a = self.walls[:, 0, :]
        ab = self.walls[:, 1, :] - a
        denom = np.maximum((ab * ab).sum(-1), 1e-12)
        self._segs = list(zip(a[:, 0].tolist(), a[:, 1].tolist(), ab[:, 0].tolist(),
                              ab[:, 1].tolist(), denom.tolist()))
        self._cell_reach = self.reach_m + 0.5 * math.sqrt(2.0) * self.res_m + 1e-6
        self._cells = self._cell_segments()

    def _cell_segments(self) -> list:
        """Per cell (row-major ids), a tuple of (ax, ay, abx, aby, denom, index) of the walls whose distance
        from the cell's centre is < reach_m + half the cell's diagonal, in index order. Each block of
        PROBE_BLOCK x PROBE_BLOCK cells is one point_segment_distance call over the walls whose bounding box
        comes near the block's (the others are farther than that from all its centres); a cell's distances
        are those of a call for its centre alone."""
        H, W = self.shape
        cells = [()] * (H * W)
        if not self._segs:
            return cells
        ox, oy, res, B = self.origin[0], self.origin[1], self.res_m, PROBE_BLOCK
        lo, hi = self.walls.min(axis=1), self.walls.max(axis=1)
        m = self._cell_reach + 1e-3
        segs = [seg + (k,) for k, seg in enumerate(self._segs)]
        near = {}
        for r0 in range(0, H, B):
            h = min(B, H - r0)
            band = np.flatnonzero((lo[:, 1] < oy + (r0 + h) * res + m) & (hi[:, 1] > oy + r0 * res - m))
            for c0 in range(0, W, B):
                w = min(B, W - c0)
                cand = band[(lo[band, 0] < ox + (c0 + w) * res + m) & (hi[band, 0] > ox + c0 * res - m)]
                if not len(cand):
                    continue
                rr, cc = np.divmod(np.arange(h * w), w)
                rr += r0
                cc += c0
                centres = np.stack([ox + (cc + 0.5) * res, oy + (rr + 0.5) * res], -1)
                at, ks = np.nonzero(point_segment_distance(centres, self.walls[cand]) < self._cell_reach)
                for cell, k in zip((rr * W + cc)[at].tolist(), cand[ks].tolist()):   # cell by cell, index order
                    near.setdefault(cell, []).append(segs[k])
        for cell, found in near.items():
            cells[cell] = tuple(found)
        return cells

    def nearest(self, x: float, y: float) -> tuple[float, int]:
        """(distance, index) of the nearest wall, the lowest index among equals, as argmin over
        point_segment_distance gives them, whenever the distance is < reach_m; otherwise the
        distance is some value >= reach_m and the index is not meaningful."""
        H, W = self.shape
        fc = (x - self.origin[0]) / self.res_m
        fr = (y - self.origin[1]) / self.res_m
        if not (0.0 <= fc < W and 0.0 <= fr < H):         # off the grid: every wall
            if not len(self._segs):
                return float("inf"), -1
            d = point_segment_distance(np.array([[x, y]]), self.walls)[0]
            k = int(np.argmin(d))
            return float(d[k]), k
        best, best_k = float("inf"), -1
        for ax, ay, abx, aby, den, k in self._cells[int(fr) * W + int(fc)]:
            apx = x - ax
            apy = y - ay
            t = (apx * abx + apy * aby) / den
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            dx = apx - t * abx
            dy = apy - t * aby
            d = math.sqrt(dx * dx + dy * dy)
            if d < best:
                best, best_k = d, k
        return best, best_k

    def min_dist(self, x: float, y: float) -> float:
        """The distance of `nearest`: exact whenever < reach_m, some value >= reach_m otherwise."""
        return self.nearest(x, y)[0]


def get_wall_probe(scene, res_m: float) -> WallProbe:
    """Cached WallProbe of a scene (shared by robot and humans; a pure function of geometry)."""
    key = ("wall_probe", round(res_m, 4))
    if key not in scene.grids:
        grids = [g for g in scene.grids.values() if isinstance(g, NavGrid)
                 and abs(g.res_m - res_m) < 1e-9]
        grid = grids[0] if grids else get_grid(scene, 0.25, res_m)
        scene.grids[key] = WallProbe(scene.walls, grid)
    return scene.grids[key]


def get_grid(scene, radius_m: float, res_m: float) -> NavGrid:
    """Cached NavGrid of a scene (clearance shared across radii)."""
    key = (round(radius_m, 4), round(res_m, 4))
    if key not in scene.grids:
        ckey = ("clearance", round(res_m, 4))
        if ckey not in scene.grids:
            scene.grids[ckey] = clearance_map(scene.walls, scene.polygons, scene.bounds, res_m)
        scene.grids[key] = build_grid(scene.walls, scene.polygons, scene.bounds, radius_m, res_m,
                                      scene.grids[ckey])
    return scene.grids[key]


@dataclass
class Field:
    """Geodesic distance field to `source_xy`: dist (n,) m per node, pred (n,) predecessor."""
    grid: NavGrid
    source_xy: np.ndarray
    source_node: int
    dist: np.ndarray
    pred: np.ndarray
    _src: tuple | None = _dc_field(default=None, repr=False, compare=False)  # lazy: source x, y, its node's offset

    def distance(self, xy) -> float:
        """Geodesic distance (m) from a world point to the source."""
        x, y = float(xy[0]), float(xy[1])
        g = self.grid
        n = g.node_xy_fast(x, y)
        d = self.dist.item(n)
        if not math.isfinite(d):
            return float("inf")
        src = self._src
        if src is None:
            sx, sy = float(self.source_xy[0]), float(self.source_xy[1])
            s = self.source_node
            nxy = g._list("node_xy")
            src = self._src = (sx, sy, math.hypot(sx - nxy[s, 0], sy - nxy[s, 1]))
        if n == self.source_node:
            return math.hypot(x - src[0], y - src[1])
        nxy = g._list("node_xy")
        return d + math.hypot(x - nxy[n, 0], y - nxy[n, 1]) + src[2]


def distance_field(grid: NavGrid, source_xy) -> Field:
    """One Dijkstra from the node nearest source_xy."""
    s = grid.node(source_xy)
    dist, pred = dijkstra(grid.graph, directed=True, indices=s, return_predecessors=True)
    return Field(grid, np.asarray(source_xy, np.float64)[:2].copy(), s, dist, pred)


def line_of_sight(grid: NavGrid, a, b, component: bool = False) -> bool:
    return bool(visible_from(grid, np.asarray(a, np.float64), np.asarray(b, np.float64)[None],
                             component)[0])


def _segments_free(grid: NavGrid, a: np.ndarray, d: np.ndarray, t: np.ndarray,
                   component: bool) -> np.ndarray:
    """Whether every sample a + t[k] * d[:, j] of segment j is on the free mask: (M,) bool.
    a (2,1,1) and d (2,M): x and y stacked, so each step is one numpy call."""
    H, W = grid.shape
    p = np.multiply.outer(d, t)            # (2, M, n); same float operations as
    p += a                                 # (a + t * d - origin) / res
    p -= grid.origin.reshape(2, 1, 1)
    p /= grid.res_m
    np.maximum(p, 0.0, out=p)              # clipping before truncation == after (both >= 0)
    np.minimum(p, np.array([[[W - 1.0]], [[H - 1.0]]]), out=p)
    ij = p.astype(np.int64)
    idx = ij[1]
    idx *= W
    idx += ij[0]
    free = (grid.free if component else grid.free_any).ravel()
    return free.take(idx).all(axis=1)


_COARSE_STRIDE = 8          # big batches: first test every 8th sample
_COARSE_MIN_POINTS = 6000   # below this many samples one full pass is cheaper
_LINSPACE = {}              # n -> (linspace(0, 1, n), its coarse subset)


def _samples(n: int) -> tuple:
    ts = _LINSPACE.get(n)
    if ts is None:
        t = np.linspace(0.0, 1.0, n)
        ts = _LINSPACE[n] = (t, t[_COARSE_STRIDE // 2::_COARSE_STRIDE])
    return ts


def visible_from(grid: NavGrid, a: np.ndarray, targets: np.ndarray, component=False) -> np.ndarray:
    """Whether each straight segment a -> targets[j] stays on the free mask: (M,) bool.
    Every segment is sampled at the same n points t = linspace(0, 1, n), n set by the longest
    (spacing <= res / 2); a point's cell is the one it falls in (clipped to the grid).
    Big batches are first tested at every few samples: a segment blocked there is blocked,
    and only the survivors get the full test (the result is the same as testing every sample)."""
    targets = np.asarray(targets, np.float64).reshape(-1, 2)
    m = len(targets)
    if m == 0:
        return np.zeros(0, bool)
    a = np.asarray(a, np.float64).reshape(2)
    d = (targets - a).T                    # (2, M)
    n = max(int(np.ceil(np.hypot(d[0], d[1]).max() / (0.5 * grid.res_m))) + 1, 2)
    t, tc = _samples(n)
    a = a.reshape(2, 1, 1)
    if m * n < _COARSE_MIN_POINTS:
        return _segments_free(grid, a, d, t, component)
    ok = _segments_free(grid, a, d, tc, component)
    idx = np.flatnonzero(ok)
    if len(idx):
        ok[idx] = _segments_free(grid, a, d[:, idx], t, component)
    return ok


def string_pull(grid: NavGrid, path: np.ndarray, max_look: int = 60) -> np.ndarray:
    """Greedy farthest-visible shortcutting of a (K,2) polyline."""
    if len(path) <= 2:
        return path
    if len(path) > 6:                       # subsample the grid path (keeps both ends)
        path = np.concatenate([path[:-1:3], path[-1:]])
    out, i = [path[0]], 0
    while i < len(path) - 1:
        vis = visible_from(grid, path[i], path[i + 1:i + 1 + max_look])
        j = i + 1 + (int(np.flatnonzero(vis).max()) if vis.any() else 0)
        out.append(path[j])
        i = j
    return np.asarray(out)


def shortest_path(field: Field, xy) -> np.ndarray:
    """Raw grid path (K,2) from world point xy to the field's source (ends exact)."""
    n = field.grid.node(xy)
    if not np.isfinite(field.dist[n]):
        return np.asarray([xy[:2]], np.float64)
    nodes, source = [n], field.source_node
    pred = memoryview(field.pred)           # scalar reads give Python ints
    while nodes[-1] != source:
        nodes.append(pred[nodes[-1]])
    pts = field.grid.node_xy[nodes]
    return np.concatenate([np.asarray(xy[:2], np.float64)[None], pts, field.source_xy[None]])


def route(field: Field, xy) -> tuple[np.ndarray, float]:
    """String-pulled route (K,2) from xy to the field's source and its length in metres."""
    wp = string_pull(field.grid, shortest_path(field, xy))
    # drop duplicated near-coincident points
    keep = np.ones(len(wp), bool)
    keep[1:] = np.hypot(*np.diff(wp, axis=0).T) > 1e-9
    wp = wp[keep]
    return wp, path_length(wp)


def path_length(pts: np.ndarray) -> float:
    return float(np.hypot(*np.diff(pts, axis=0).T).sum()) if len(pts) > 1 else 0.0


def _clear_nodes(grid: NavGrid, min_clearance_m: float) -> np.ndarray:
    """(n,) bool: the nodes whose cell's clearance is >= min_clearance_m (cached on the grid)."""
    key = ("clear_nodes", float(min_clearance_m))
    ok = grid._py.get(key)
    if ok is None:
        ok = grid._py[key] = grid.clearance.ravel()[grid.cell_of_node] >= min_clearance_m
    return ok


def sample_point(grid: NavGrid, rng: np.random.Generator, min_clearance_m: float = 0.0):
    """Uniform navigable point (cell centre + jitter) with clearance >= min_clearance_m."""
    cand = grid.cell_of_node
    if min_clearance_m > grid.radius_m:
        key = ("clear_cells", float(min_clearance_m))
        clear = grid._py.get(key)
        if clear is None:
            ok = _clear_nodes(grid, min_clearance_m)
            clear = grid._py[key] = cand[ok] if ok.any() else cand
        cand = clear
    n = int(grid.node_of_cell[cand[rng.integers(len(cand))]])
    return grid.node_xy[n].copy()


def sample_start_goal(grid: NavGrid, rng: np.random.Generator, min_m: float, max_m: float,
                      min_clearance_m: float = 0.0, tries: int = 50):
    """(start (2,), goal (2,), goal Field) with geodesic start-goal distance in [min_m, max_m]."""
    for _ in range(tries):
        goal = sample_point(grid, rng, min_clearance_m)
        f = distance_field(grid, goal)
        d = f.dist                                 # node_of_cell[cell_of_node] is every node in order
        ok = (d >= min_m) & (d <= max_m) & np.isfinite(d)
        if min_clearance_m > grid.radius_m:
            ok &= _clear_nodes(grid, min_clearance_m)
        if ok.any():
            n = rng.choice(np.flatnonzero(ok))
            start = grid.node_xy[n].copy()
            if min_m <= f.distance(start) <= max_m:
                return start, goal, f
    raise RuntimeError(f"no start/goal pair with geodesic distance in [{min_m}, {max_m}] m")
