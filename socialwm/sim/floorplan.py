"""Procedural indoor floorplans as axis-aligned boxes (walls and furniture), in metres.

Two generators with different layout statistics:
  home      apartment: one corridor, 2-4 rooms (3-6 m) on each side, 0.9-1.1 m doorways,
            some room-to-room doors, furniture against walls and tables in the middle.
  transfer  office: a longer, wider corridor with narrower rooms on both sides, an optional
            cross corridor, 0.95-1.2 m doorways, desks and corridor pillars.
A box is (x0, y0, x1, y1, texture_id); texture ids 0-3 belong to home, 4-7 to transfer.
"""
from __future__ import annotations

import numpy as np

WALL_THICKNESS_M = 0.1

# (texture id, base colour) palettes; the renderer modulates the colour by the texture pattern
HOME_WALL_RGB = np.array([[214, 196, 170], [180, 205, 190], [205, 180, 185], [190, 190, 215]], np.uint8)
HOME_FURNITURE_RGB = np.array([[120, 80, 50], [150, 110, 70], [90, 60, 40]], np.uint8)
OFFICE_WALL_RGB = np.array([[170, 175, 180], [150, 165, 190], [200, 200, 195]], np.uint8)
OFFICE_FURNITURE_RGB = np.array([[60, 60, 70], [110, 110, 120], [40, 70, 110]], np.uint8)


def _hwall(y, x0, x1, doors, tex, rgb):
    """Horizontal wall on line y from x0 to x1 with door gaps [(centre_x, width)]."""
    t = WALL_THICKNESS_M / 2
    cuts = sorted((c - w / 2, c + w / 2) for c, w in doors)
    boxes, cur = [], x0 - t
    for a, b in cuts:
        if a > cur:
            boxes.append((cur, y - t, a, y + t, tex, rgb))
        cur = b
    if x1 + t > cur:
        boxes.append((cur, y - t, x1 + t, y + t, tex, rgb))
    return boxes


def _vwall(x, y0, y1, doors, tex, rgb):
    return [(bx0, by0, bx1, by1, tex, rgb) for (by0, bx0, by1, bx1, tex, rgb) in
            [(b[0], b[1], b[2], b[3], b[4], b[5]) for b in _hwall(x, y0, y1, doors, tex, rgb)]]


def _partition(total, n, lo, rng):
    """Split `total` into n parts each >= lo, random jitter."""
    if n <= 1:
        return [total]
    w = np.full(n, total / n) + rng.uniform(-0.6, 0.6, n)
    w = np.maximum(w, lo)
    return list(w / w.sum() * total)


def _place_furniture(rng, room, doors_xy, n, tex, palette, out, table_prob=0.35,
                     size_w=(0.5, 1.6), size_d=(0.4, 0.9)):
    """Boxes inside room=(x0,y0,x1,y1): against a wall or as a free-standing table,
    kept >= 1.2 m from every door centre and >= 0.8 m from other furniture."""
    x0, y0, x1, y1 = room
    placed = []
    m = WALL_THICKNESS_M / 2 + 0.03
    for _ in range(n):
        for _try in range(12):
            w, d = rng.uniform(*size_w), rng.uniform(*size_d)
            if rng.random() < table_prob:        # free standing, passage all around
                bw, bh = (w, d) if rng.random() < 0.5 else (d, w)
                if x1 - x0 - bw < 2.0 or y1 - y0 - bh < 2.0:
                    continue
                bx = rng.uniform(x0 + 0.9, x1 - 0.9 - bw)
                by = rng.uniform(y0 + 0.9, y1 - 0.9 - bh)
            else:                                  # against one wall
                side = rng.integers(4)
                if side in (0, 1):                 # bottom / top wall: long side horizontal
                    bw, bh = w, d
                    if x1 - x0 - bw < 2 * m:
                        continue
                    bx = rng.uniform(x0 + m, x1 - m - bw)
                    by = y0 + m if side == 0 else y1 - m - bh
                else:
                    bw, bh = d, w
                    if y1 - y0 - bh < 2 * m:
                        continue
                    by = rng.uniform(y0 + m, y1 - m - bh)
                    bx = x0 + m if side == 2 else x1 - m - bw
            box = (bx, by, bx + bw, by + bh)
            if any(_point_box_dist(p, box) < 1.2 for p in doors_xy):
                continue
            if any(_box_box_gap(box, o) < 0.8 for o in placed):
                continue
            placed.append(box)
            out.append((*box, tex, palette[rng.integers(len(palette))]))
            break


def _point_box_dist(p, b):
    dx = max(b[0] - p[0], 0.0, p[0] - b[2])
    dy = max(b[1] - p[1], 0.0, p[1] - b[3])
    return float(np.hypot(dx, dy))


def _box_box_gap(a, b):
    dx = max(b[0] - a[2], a[0] - b[2], 0.0)
    dy = max(b[1] - a[3], a[1] - b[3], 0.0)
    return float(np.hypot(dx, dy))


def _corridor_building(rng, widths_top, widths_bot, depth_top, depth_bot, corridor_w, door_w,
                       side_door_prob, wall_palette, wall_tex0, furn, furn_palette, furn_tex,
                       cross_corridor=None, layout=None):
    """Rooms above and below one horizontal corridor. Returns boxes, rooms, doors.
    layout (a dict or None) receives "rooms": room rectangles, the corridor's first, and "gaps":
    door openings (centre x, centre y, width, axis of the wall line 0 = horizontal, 1 = vertical)."""
    L = float(sum(widths_top))
    yb, yc = depth_bot, depth_bot + corridor_w
    if layout is not None:
        layout.setdefault("gaps", [])
    H = yc + depth_top
    boxes, rooms, doors = [], [], []
    outer_rgb = wall_palette[0]
    # outer shell
    boxes += _hwall(0.0, 0.0, L, [], wall_tex0, outer_rgb)
    boxes += _hwall(H, 0.0, L, [], wall_tex0, outer_rgb)
    boxes += _vwall(0.0, 0.0, H, [], wall_tex0, outer_rgb)
    boxes += _vwall(L, 0.0, H, [], wall_tex0, outer_rgb)
    for side, widths, (ry0, ry1), wall_y in (("bot", widths_bot, (0.0, yb), yb),
                                            ("top", widths_top, (yc, H), yc)):
        xs = np.concatenate([[0.0], np.cumsum(widths)])
        corr_doors = []
        for i in range(len(widths)):
            rx0, rx1 = xs[i], xs[i + 1]
            if cross_corridor is not None and abs((rx0 + rx1) / 2 - cross_corridor[0]) < 1e-6:
                continue                                   # this slot is the cross corridor
            w = rng.uniform(*door_w)
            c = rng.uniform(rx0 + 0.5 + w / 2, rx1 - 0.5 - w / 2)
            corr_doors.append((c, w))
            doors.append((c, wall_y))
            if layout is not None:
                layout["gaps"].append((c, wall_y, w, 0))
            rooms.append(((rx0, ry0, rx1, ry1), [(c, wall_y)]))
        if cross_corridor is not None:
            cx0, cx1 = cross_corridor[1]
            corr_doors.append(((cx0 + cx1) / 2, cx1 - cx0 - 0.02))
        tex = wall_tex0 + (1 if side == "top" else 2)
        boxes += _hwall(wall_y, 0.0, L, corr_doors, tex, wall_palette[1 + (side == "top")])
        for i in range(1, len(widths)):
            x = xs[i]
            side_doors = []
            left_cross = cross_corridor is not None and (abs(xs[i - 1] - cross_corridor[1][0]) < 1e-6
                                                        or abs(x - cross_corridor[1][0]) < 1e-6)
            if rng.random() < side_door_prob and not left_cross and ry1 - ry0 > 2.2:
                w = rng.uniform(*door_w)
                c = rng.uniform(ry0 + 0.5 + w / 2, ry1 - 0.5 - w / 2)
                side_doors.append((c, w))
                doors.append((x, c))
                if layout is not None:
                    layout["gaps"].append((x, c, w, 1))
                for r in rooms:
                    rb = r[0]
                    if rb[1] == ry0 and (abs(rb[0] - x) < 1e-6 or abs(rb[2] - x) < 1e-6):
                        r[1].append((x, c))
            boxes += _vwall(x, ry0, ry1, side_doors, tex, wall_palette[1 + (side == "top")])
    if layout is not None:
        layout["rooms"] = [(0.0, yb, L, yc)] + [tuple(map(float, r[0])) for r in rooms]
    for (room, room_doors) in rooms:
        _place_furniture(rng, room, room_doors, rng.integers(furn[0], furn[1] + 1), furn_tex,
                         furn_palette, boxes)
    return boxes, rooms, doors, (0.0, 0.0, L, H)


def home_floorplan(rng: np.random.Generator, layout=None):
    """Apartment: (boxes, bounds). layout: see `_corridor_building` (filled in place when given;
    the boxes do not depend on it)."""
    n_top = int(rng.integers(2, 5))
    widths_top = list(rng.uniform(3.0, min(5.5, 19.0 / n_top), n_top))
    L = sum(widths_top)
    n_bot = int(np.clip(round(L / rng.uniform(3.5, 5.5)), 1, 5))
    widths_bot = _partition(L, n_bot, 3.0, rng)
    boxes, rooms, doors, bounds = _corridor_building(
        rng, widths_top, widths_bot, rng.uniform(3.0, 5.0), rng.uniform(3.0, 5.0),
        rng.uniform(1.4, 2.0), (0.9, 1.1), 0.4, HOME_WALL_RGB, 0, (0, 3),
        HOME_FURNITURE_RGB, 3, layout=layout)
    return boxes, bounds


def transfer_floorplan(rng: np.random.Generator):
    """Office: (boxes, bounds)."""
    n = int(rng.integers(4, 7))
    widths = list(rng.uniform(2.5, 3.6, n))
    cross = None
    if rng.random() < 0.6:                                  # one slot becomes a cross corridor
        k = int(rng.integers(1, n - 1))
        widths[k] = float(rng.uniform(1.6, 2.2))
        xs = np.concatenate([[0.0], np.cumsum(widths)])
        cross = ((xs[k] + xs[k + 1]) / 2, (xs[k], xs[k + 1]))
    L = sum(widths)
    corridor_w = rng.uniform(1.8, 2.6)
    depth_bot = rng.uniform(3.0, 4.5)
    boxes, rooms, doors, bounds = _corridor_building(
        rng, widths, widths, rng.uniform(3.0, 4.5), depth_bot, corridor_w,
        (0.95, 1.2), 0.25, OFFICE_WALL_RGB, 4, (1, 2), OFFICE_FURNITURE_RGB, 7,
        cross_corridor=cross)
    if corridor_w > 2.2:                                    # pillars along the corridor wall
        y = depth_bot + WALL_THICKNESS_M / 2
        for x in np.arange(3.0, L - 2.0, rng.uniform(4.0, 6.0)):
            if cross is not None and cross[1][0] - 0.6 < x < cross[1][1] + 0.6:
                continue
            if any(abs(d[0] - x) < 1.3 for d in doors):
                continue
            boxes.append((x - 0.2, y, x + 0.2, y + 0.4, 7, OFFICE_FURNITURE_RGB[0]))
    return boxes, bounds


def boxes_to_segments(boxes):
    """boxes -> walls (S,2,2) float64, wall_texture (S,) int64, wall_rgb (S,3) uint8,
    polygons list of (4,2) counter-clockwise (for ORCA obstacles)."""
    segs, tex, rgb, polys = [], [], [], []
    for (x0, y0, x1, y1, t, c) in boxes:
        p = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)   # CCW
        polys.append(p)
        for i in range(4):
            segs.append([p[i], p[(i + 1) % 4]])
            tex.append(t)
            rgb.append(c)
    return (np.asarray(segs, np.float64), np.asarray(tex, np.int64),
            np.asarray(rgb, np.uint8).reshape(-1, 3), polys)
