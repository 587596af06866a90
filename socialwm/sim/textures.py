"""Procedural wall, floor and ceiling textures of the egocentric renderer (deterministic: fixed seeds).

Walls: 8 tables of palette levels (V = 128 texels up from the floor, U = 64 texels along the
wall, 50 texels per metre), each with prefiltered (blurred) copies, one per mip level, that the
renderer picks per column by distance against aliasing. A level <= 23 darkens the wall's base
colour, a level above blends it toward off-white (mortar, grout, skirting): `level_weights`.
Floor / ceiling: one RGB pair per style ('home': wooden planks under plaster, 'transfer': carpet
tiles under acoustic tiles), periodic over 2.56 m, as mipmap pyramids (`flat_pyramids`).
"""
from __future__ import annotations

import functools

import numpy as np

WALL_TEXTURE_NAMES = ("plain_noise", "bricks", "vertical_panels", "stripes",
                      "wallpaper_dots", "wood_boards", "tiles", "wainscot")

TEXELS_PER_M = 50.0          # texture resolution on walls, floor and ceiling
WALL_U = 64                  # wall texture period along the wall: 1.28 m (power of two)
WALL_V = 128                 # wall texture height: 2.56 m, not periodic
FLAT_N = 128                 # floor / ceiling texture period: 2.56 m (power of two)
N_LEVELS = 32                # palette levels of a wall texture
WALL_MIP_SIGMAS = (0.0, 0.9, 1.8, 3.6, 7.2)   # texels; blur per wall mip level
FLAT_MIPS = 6                # floor / ceiling mipmap levels: sides 128 .. 4 texels
OFFWHITE_RGB = np.array([226, 222, 214], np.float32)   # what levels above 23 blend toward


def _smooth_noise(rng, shape, sigma, periodic_axes=(0, 1)):
    """Gaussian-filtered white noise with unit std, periodic (FFT blur)."""
    x = rng.standard_normal(shape)
    x = _blur_periodic(x, sigma)
    return x / (x.std() + 1e-9)


def _blur_periodic(img, sigma):
    """Periodic Gaussian blur over the first two axes (float64), via FFT."""
    if sigma <= 0:
        return np.asarray(img, np.float64)
    img = np.asarray(img, np.float64)
    h, w = img.shape[:2]
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    g = np.exp(-2.0 * (np.pi * sigma) ** 2 * (fx ** 2 + fy ** 2))
    if img.ndim == 3:
        g = g[:, :, None]
    return np.real(np.fft.ifft2(np.fft.fft2(img, axes=(0, 1)) * g, axes=(0, 1)))


def _mip_pyramid(tex):
    """(N, N, 3) periodic texture -> list of levels m = 0..FLAT_MIPS-1 of side N >> m
    (pre-blurred, then block means)."""
    out = [np.asarray(tex, np.float64)]
    n = tex.shape[0]
    for m in range(1, FLAT_MIPS):
        b = 1 << m
        t = _blur_periodic(tex, 0.3 * b)
        out.append(t.reshape(n // b, b, n // b, b, 3).mean(axis=(1, 3)))
    return out


def _blur_wall(levels, sigma):
    """Blur a (V, U) wall level table: periodic along u, mirrored (non-periodic) along v."""
    if sigma <= 0:
        return levels.astype(np.float64)
    ext = np.concatenate([levels, levels[::-1]], axis=0).astype(np.float64)
    return _blur_periodic(ext, sigma)[: levels.shape[0]]


@functools.lru_cache(maxsize=1)
def wall_mip_tables():
    """(8, mips, U, V) uint8 palette levels: every texture at every prefilter level."""
    levels = _wall_level_tables()
    mips = np.stack([np.stack([np.round(np.clip(_blur_wall(t, s), 0, N_LEVELS - 1))
                               for s in WALL_MIP_SIGMAS]) for t in levels])
    return mips.transpose(0, 1, 3, 2).astype(np.uint8)


def _wall_level_tables():
    """(8, V, U) float palette levels in [0, 31]. Levels <= 23 darken the base colour,
    levels above blend it toward off-white (mortar, grout, skirting)."""
    rng = np.random.default_rng(12345)
    V, U = WALL_V, WALL_U
    vv, uu = np.mgrid[0:V, 0:U]          # v: texel rows from the floor up, u: along the wall
    fine = lambda amp: amp * rng.standard_normal((V, U))  # noqa: E731
    tabs = []

    # 0 plain with noise
    t = 19.0 + 1.2 * _smooth_noise(rng, (V, U), 4.0) + fine(0.6)
    tabs.append(t)

    # 1 bricks: courses 5 texels (0.1 m) with 1 mortar row, bricks 16 texels (0.32 m)
    course = vv // 5
    shift = np.where(course % 2 == 0, 0, 8)
    brick_u = (uu + shift) % U
    brick_id = course * 4 + brick_u // 16
    tone = rng.uniform(-3.0, 3.0, brick_id.max() + 1)[brick_id]
    t = 17.0 + tone + fine(0.8)
    mortar = (vv % 5 == 4) | (brick_u % 16 == 15)
    t = np.where(mortar, 27.0 + fine(0.5), t)
    tabs.append(t)

    # 2 vertical panels: 0.32 m wide with a dark groove and a lit edge
    pu = uu % 16
    tone = rng.uniform(-1.5, 1.5, U // 16)[uu // 16]
    t = 19.0 + tone + 0.8 * _smooth_noise(rng, (V, U), 2.0)
    t = np.where(pu == 0, 7.0, t)
    t = np.where(pu == 1, 23.0, t)
    tabs.append(t)

    # 3 stripes: alternating 8-texel vertical bands with thin pinstripes
    band = (uu // 8) % 2
    t = np.where(band == 0, 21.0, 14.0) + fine(0.5)
    t = np.where(uu % 8 == 4, np.where(band == 0, 16.0, 19.0), t)
    tabs.append(t)

    # 4 wallpaper dots on a staggered 8 x 8 grid
    row = vv // 8
    du = ((uu + 4 * (row % 2)) % 8) - 3.5
    dv = (vv % 8) - 3.5
    t = 22.0 + fine(0.4)
    t = np.where(du ** 2 + dv ** 2 < 4.0, 11.0, t)
    tabs.append(t)

    # 5 horizontal wood boards, 8 texels high, with grain and dark seams
    board = vv // 8
    off = rng.integers(0, U, board.max() + 1)[board]
    grain = np.sin(((uu + off) % U) * (2 * np.pi / U) * 3 + 0.9 * (vv % 8)
                   + 2.0 * _smooth_noise(rng, (V, U), 3.0))
    tone = rng.uniform(-2.0, 2.0, board.max() + 1)[board]
    t = 13.0 + 2.5 * grain + tone + fine(0.6)
    t = np.where(vv % 8 == 7, 5.0, t)
    tabs.append(t)

    # 6 tiles: 8 x 8 texels (0.16 m) with light grout
    tid = (vv // 8) * 8 + uu // 8
    tone = rng.uniform(-1.5, 1.5, tid.max() + 1)[tid]
    t = 21.0 + tone + fine(0.3)
    t = np.where((vv % 8 == 7) | (uu % 8 == 7), 28.0, t)
    tabs.append(t)

    # 7 wainscot: framed light panels below 0.9 m, rail, plain wall above
    rail_v = 45  # 0.9 m
    pu = uu % 32
    t = 19.0 + 0.8 * _smooth_noise(rng, (V, U), 4.0)
    low = vv < rail_v
    panel = 26.0 + np.where((pu == 3) | (pu == 28) | (vv == 10) | (vv == rail_v - 5), -8.0, 0.0)
    t = np.where(low, panel, t)
    t = np.where((vv >= rail_v) & (vv < rail_v + 2), 29.0, t)
    t = np.where(vv == rail_v + 2, 9.0, t)
    tabs.append(t)

    tabs = np.stack(tabs)
    # skirting board on every wall: 0.1 m light board with a shadow line on top
    tabs[:, 0:5, :] = 27.0
    tabs[:, 5, :] = 8.0
    return np.clip(tabs, 0, N_LEVELS - 1)


def level_weights():
    """Palette level -> (base colour gain, off-white blend weight), shape (L,), (L,)."""
    lv = np.arange(N_LEVELS, dtype=np.float64)
    gain = np.where(lv <= 23, 0.3 + 0.7 * lv / 23.0, 1.0)
    white = np.where(lv <= 23, 0.0, (lv - 23.0) / 8.0)
    return (gain * (1 - white)).astype(np.float32), white.astype(np.float32)


@functools.lru_cache(maxsize=1)
def flat_pyramids():
    """{style: (floor mip levels, ceiling mip levels)} of the floor / ceiling textures."""
    return {style: tuple(_mip_pyramid(t) for t in pair)
            for style, pair in _flat_textures().items()}


def _flat_textures():
    """RGB float tables (N, N, 3), axis 0 = world y texels, axis 1 = world x texels.
    Returns {style: (floor, ceiling)}."""
    rng = np.random.default_rng(6789)
    N = FLAT_N
    yy, xx = np.mgrid[0:N, 0:N]
    fine = lambda amp: amp * rng.standard_normal((N, N, 1))  # noqa: E731

    # home floor: wooden planks 0.16 m wide along x, 1.28 m long, staggered
    plank_row = yy // 8
    off = rng.integers(0, 64, plank_row.max() + 1)[plank_row]
    px = (xx + off) % N
    pid = plank_row * 2 + px // 64
    tone = rng.uniform(-0.12, 0.12, pid.max() + 1)[pid][..., None]
    grain = np.sin(px * (2 * np.pi / 64) * 5 + 1.3 * (yy % 8)
                   + 1.5 * _smooth_noise(rng, (N, N), 2.0))[..., None]
    wood = np.array([156, 108, 66], np.float64) * (1 + tone + 0.08 * grain) + fine(4.0)
    seam = ((yy % 8) == 7) | ((px % 64) == 63)
    wood = np.where(seam[..., None], np.array([70, 48, 30.0]), wood)

    # home ceiling: warm white plaster with faint noise
    home_ceil = (np.array([236, 232, 224], np.float64)
                 * (1 + 0.012 * _smooth_noise(rng, (N, N), 3.0))[..., None] + fine(1.5))

    # transfer floor: grey carpet tiles 0.64 m (32 texels), alternating tone, fibre noise
    tile = (yy // 32) * 4 + xx // 32
    checker = ((yy // 32 + xx // 32) % 2).astype(np.float64)[..., None]
    tone = rng.uniform(-0.05, 0.05, tile.max() + 1)[tile][..., None]
    fibre = 0.06 * _smooth_noise(rng, (N, N), 0.7)[..., None]
    carpet = (np.array([118, 120, 126], np.float64) * (1 + tone - 0.07 * checker + fibre)
              + fine(3.0))
    seam = ((yy % 32) == 0) | ((xx % 32) == 0)
    carpet = np.where(seam[..., None], carpet * 0.75, carpet)

    # transfer ceiling: acoustic tiles 0.64 m with grey T-bars, some light panels
    tid = (yy // 32) * 4 + xx // 32
    speck = 0.05 * rng.standard_normal((N, N))[..., None]
    acoustic = np.array([212, 212, 206], np.float64) * (1 + speck)
    light = np.isin(tid, [5, 15])[..., None]
    acoustic = np.where(light, np.array([252, 252, 246.0]), acoustic)
    tbar = ((yy % 32) < 1) | ((xx % 32) < 1)
    acoustic = np.where(tbar[..., None], np.array([150, 150, 148.0]), acoustic)

    return {"home": (wood, home_ceil), "transfer": (carpet, acoustic)}



# ----------------------------------------------------------------------------------------------
# Distinct home appearance (sim.appearance: distinct)
# ----------------------------------------------------------------------------------------------

N_DECAL = 16                 # per-segment decal colours, palette levels N_LEVELS .. N_LEVELS + 15
DECAL_FRAME, DECAL_WIN_FRAME, DECAL_GLASS_HI, DECAL_GLASS_LO, DECAL_PIC_FRAME = range(5)
DECAL_PIC0 = 5               # picture j uses decal colours DECAL_PIC0 + 3 j .. + 2 (j < 3)
ROOM_GRID_RES_M = 0.05       # cell size of the floor material grid
HOME_FURNITURE_TEX = 3       # texture id of home furniture boxes in the floorplan


@functools.lru_cache(maxsize=1)
def floor_material_pyramids():
    """Mipmap pyramids of the floor materials of distinct homes (planks of several tones and
    widths, tiles, carpets): a tuple of `_mip_pyramid` lists, one per material."""
    return tuple(_mip_pyramid(t) for t in _floor_materials())


def _floor_materials():
    """(K, N, N, 3) float RGB floor tables, periodic over 2.56 m (axis 0 = world y texels)."""
    rng = np.random.default_rng(4242)
    N = FLAT_N
    yy, xx = np.mgrid[0:N, 0:N]

    def planks(rgb, width, seam):
        row = yy // width
        off = rng.integers(0, 64, row.max() + 1)[row]
        px = (xx + off) % N
        pid = row * 2 + px // 64
        tone = rng.uniform(-0.1, 0.1, pid.max() + 1)[pid][..., None]
        grain = np.sin(px * (2 * np.pi / 64) * 5 + 1.3 * (yy % width)
                       + 1.5 * _smooth_noise(rng, (N, N), 2.0))[..., None]
        t = np.array(rgb, np.float64) * (1 + tone + 0.07 * grain) + 3.0 * rng.standard_normal((N, N, 1))
        edge = ((yy % width) == width - 1) | ((px % 64) == 63)
        return np.where(edge[..., None], np.array(rgb, np.float64) * seam, t)

    def tiles(rgb_a, rgb_b, size, grout):
        tid = (yy // size) * (N // size) + xx // size
        check = ((yy // size + xx // size) % 2)[..., None]
        base = np.where(check == 0, np.array(rgb_a, np.float64), np.array(rgb_b, np.float64))
        tone = rng.uniform(-0.04, 0.04, tid.max() + 1)[tid][..., None]
        t = base * (1 + tone) + 2.0 * rng.standard_normal((N, N, 1))
        g = ((yy % size) == 0) | ((xx % size) == 0)
        return np.where(g[..., None], np.array(grout, np.float64), t)

    def carpet(rgb):
        fibre = 0.07 * _smooth_noise(rng, (N, N), 0.7)[..., None]
        blotch = 0.05 * _smooth_noise(rng, (N, N), 8.0)[..., None]
        return np.array(rgb, np.float64) * (1 + fibre + blotch) + 3.0 * rng.standard_normal((N, N, 1))

    mats = [planks((196, 156, 104), 8, 0.55),        # light oak
            planks((112, 72, 46), 8, 0.5),           # walnut
            planks((158, 150, 138), 16, 0.6),        # grey-washed wide boards
            planks((178, 118, 64), 16, 0.5),         # honey wide boards
            tiles((226, 224, 216), (48, 48, 54), 16, (120, 120, 120)),   # black / white checker
            tiles((212, 196, 168), (204, 188, 160), 16, (170, 160, 140)),  # beige stone
            tiles((182, 98, 66), (170, 90, 60), 16, (210, 200, 185)),    # terracotta
            carpet((74, 92, 142)),                   # blue carpet
            carpet((132, 58, 64)),                   # burgundy carpet
            carpet((160, 150, 120))]                 # sand carpet
    return np.stack(mats)


@functools.lru_cache(maxsize=1)
def drifted_wall_tables():
    """(mips, 3, 8, U, V) uint8: `wall_mip_tables` with the wall's own levels (<= 23) shifted by
    -1, 0, +1 (tone drift along a distinct home's walls), mortar / trim levels unchanged."""
    lv = wall_mip_tables().astype(np.int16).transpose(1, 0, 2, 3)       # (M, 8, U, V)
    out = [np.where(lv <= 23, np.clip(lv + d, 0, 23), lv) for d in (-1, 0, 1)]
    return np.ascontiguousarray(np.stack(out, axis=1).astype(np.uint8))


def _hsv(h, s, v):
    """HSV in [0, 1] -> RGB float 0..255."""
    i = int(h * 6) % 6
    f = h * 6 - int(h * 6)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return np.array(rgb) * 255.0


class HomeAppearance:
    """Per-scene look of a distinct home, deterministic from the scene seed.

    walls (S, 2, 2): the scene's wall segments split where a face passes from one room to the
    next (the same lines; the renderer casts against these);
    wall_texture (S,), wall_rgb (S, 3): per-segment texture kind and base colour (the room a face
    looks into, or the furniture piece); atlas (mips, cols, WALL_V) uint8 palette levels: every
    segment's own, non-repeating strip (u0[s] .. u0[s] + ulen[s] texel columns) with a per-wall
    phase and slow tone drift, door frames, windows and pictures painted as decal levels
    (>= N_LEVELS) whose colours are decal_rgb (S, N_DECAL, 3); floor_grid (ny, nx) int16 floor
    material per ROOM_GRID_RES_M cell from grid_origin (x, y) m; key identifies it."""

    def __init__(self, walls, wall_texture, wall_rgb, layout, bounds, seed):
        rng = np.random.default_rng([int(seed), 0xD157])
        walls = np.asarray(walls, np.float64)
        S = len(walls)
        t = 0.1
        rooms = list(layout["rooms"])
        R = len(rooms)
        # ----- per-room wall kind / colour and floor material -----
        kinds = np.array([0, 1, 2, 3, 4, 5, 6, 7])
        pk = np.array([3, 0.5, 1.5, 1.5, 2, 1, 1, 2.0])
        first = rng.choice(kinds, min(R, len(kinds)), replace=False, p=pk / pk.sum())  # rooms differ
        room_tex = np.concatenate([first, rng.choice(kinds, R - len(first), p=pk / pk.sum())])
        room_tex[0] = rng.choice([0, 7, 2])                   # corridor: plain, wainscot, panels
        hues = (rng.random() + np.arange(R) * 0.618034) % 1.0  # spread hues over the rooms
        room_rgb = np.stack([_hsv(hues[i], rng.uniform(0.12, 0.45), rng.uniform(0.72, 0.93))
                             for i in range(R)])
        n_mat = len(_floor_materials_names())
        order = rng.permutation(n_mat)
        room_mat = np.array([order[i % n_mat] for i in range(R)])
        # room id grid (cells by centre), corridor first, rooms painted over it
        x0, y0 = bounds[0] - t, bounds[1] - t
        nx = int(np.ceil((bounds[2] - bounds[0] + 2 * t) / ROOM_GRID_RES_M)) + 1
        ny = int(np.ceil((bounds[3] - bounds[1] + 2 * t) / ROOM_GRID_RES_M)) + 1
        cx = x0 + (np.arange(nx) + 0.5) * ROOM_GRID_RES_M
        cy = y0 + (np.arange(ny) + 0.5) * ROOM_GRID_RES_M
        room_id = np.full((ny, nx), -1, np.int32)
        for i, (rx0, ry0, rx1, ry1) in enumerate(rooms):
            room_id[np.ix_((cy >= ry0) & (cy < ry1), (cx >= rx0) & (cx < rx1))] = i
        self.grid_origin = (x0, y0)
        self.floor_grid = room_mat[np.maximum(room_id, 0)].astype(np.int16)

        def room_at(p):
            ix = np.clip(((p[:, 0] - x0) / ROOM_GRID_RES_M).astype(int), 0, nx - 1)
            iy = np.clip(((p[:, 1] - y0) / ROOM_GRID_RES_M).astype(int), 0, ny - 1)
            return room_id[iy, ix]

        # ----- segments split where they pass from one room to the next (same lines) -----
        walls, parent, offset = _split_at_rooms(walls, rooms)
        S = len(walls)
        p0, p1 = walls[:, 0], walls[:, 1]
        e = p1 - p0
        seg_len = np.hypot(e[:, 0], e[:, 1])
        normal = np.stack([e[:, 1], -e[:, 0]], 1) / np.maximum(seg_len, 1e-9)[:, None]  # outward (CCW)
        face_room = room_at((p0 + p1) / 2 + 0.08 * normal)
        # pieces shorter than a wall's thickness (inside a junction) take a neighbour's room,
        # then consecutive pieces that face the same room merge back into one segment
        short = seg_len < t + 0.02
        for i in np.flatnonzero(short):
            if i > 0 and parent[i - 1] == parent[i]:
                face_room[i] = face_room[i - 1]
        for i in np.flatnonzero(short)[::-1]:
            if i + 1 < S and parent[i + 1] == parent[i] and (i == 0 or parent[i - 1] != parent[i]):
                face_room[i] = face_room[i + 1]
        new_run = np.ones(S, bool)
        new_run[1:] = (parent[1:] != parent[:-1]) | (face_room[1:] != face_room[:-1])
        first = np.flatnonzero(new_run)
        last = np.append(first[1:], S) - 1
        walls = np.stack([walls[first, 0], walls[last, 1]], axis=1)
        parent, offset, face_room = parent[first], offset[first], face_room[first]
        S = len(walls)
        p0, p1 = walls[:, 0], walls[:, 1]
        e = p1 - p0
        seg_len = np.hypot(e[:, 0], e[:, 1])
        tex = np.asarray(wall_texture, np.int64)[parent]
        rgb = np.asarray(wall_rgb, np.float64).reshape(-1, 3)[parent]
        furn = tex == HOME_FURNITURE_TEX
        wall_face = ~furn & (face_room >= 0)
        tex[wall_face] = room_tex[face_room[wall_face]]
        rgb[wall_face] = room_rgb[face_room[wall_face]]
        furn_kinds = np.array([5, 2, 6, 0, 3])
        furn_rgb = np.array([[150, 100, 60], [95, 62, 40], [200, 190, 170], [60, 80, 110],
                             [170, 60, 50], [80, 110, 80], [210, 210, 205], [120, 120, 125],
                             [185, 145, 95], [45, 45, 50]], np.float64)
        for b in np.unique(parent[furn] // 4):                 # 4 segments per box
            s4 = (parent // 4) == b
            tex[s4] = rng.choice(furn_kinds)
            rgb[s4] = furn_rgb[rng.integers(len(furn_rgb))] * rng.uniform(0.9, 1.1)
        self.wall_texture = tex
        self.wall_rgb = np.round(np.clip(rgb, 0, 255)).astype(np.uint8)

        # ----- atlas: each segment's own strip with a per-wall phase and tone drift -----
        k = TEXELS_PER_M
        ulen = np.where(wall_face | furn, np.maximum(np.ceil(seg_len * k).astype(np.int64), 1), 1)
        u0 = np.concatenate([[0], np.cumsum(ulen)[:-1]])
        cols = int(ulen.sum())
        seg_of = np.repeat(np.arange(S), ulen)
        ucol = np.arange(cols) - u0[seg_of]
        n_par = int(parent.max()) + 1 if S else 0
        phase = rng.integers(0, WALL_U, n_par)                 # per original wall: pieces join up
        drift_p = rng.uniform(2.0, 5.0, n_par) * k
        drift_a = rng.uniform(0.0, 2 * np.pi, n_par)
        par = parent[seg_of]
        upar = ucol + np.round(offset * k).astype(np.int64)[seg_of]   # texel along the original wall
        drift = np.round(1.2 * np.sin(2 * np.pi * upar / drift_p[par] + drift_a[par])).astype(np.int64)
        atlas = drifted_wall_tables()[:, drift + 1, tex[seg_of] % len(WALL_TEXTURE_NAMES),
                                      (upar + phase[par]) % WALL_U, :]           # (M, cols, V)

        decal = np.zeros((S, N_DECAL, 3), np.float64)
        frame_rgb = np.array([[236, 232, 222], [92, 60, 40], [60, 62, 66], [170, 40, 40]], np.float64)
        scene_frame = frame_rgb[rng.choice(4, p=[0.5, 0.25, 0.15, 0.1])]
        decal[:, DECAL_FRAME] = scene_frame
        decal[:, DECAL_WIN_FRAME] = (240, 240, 236)
        decal[:, DECAL_GLASS_HI] = (214, 234, 252)
        decal[:, DECAL_GLASS_LO] = (168, 196, 214)

        def paint(s, ua, ub, va, vb, level):
            ua, ub = max(int(ua), 0), min(int(ub), int(ulen[s]))
            va, vb = max(int(va), 0), min(int(vb), WALL_V)
            if ub > ua and vb > va:
                atlas[:, u0[s] + ua: u0[s] + ub, va:vb] = N_LEVELS + level

        # door frames: jambs whole, 0.1 m bands on the faces next to each opening
        edges = []
        for (gx, gy, gw, axis) in layout["gaps"]:
            for sgn in (-1, 1):
                for side in (-t / 2, t / 2):
                    edges.append((gx + sgn * gw / 2, gy + side) if axis == 0 else (gx + side, gy + sgn * gw / 2))
        edges = np.asarray(edges, np.float64).reshape(-1, 2)
        if len(edges):
            near0 = (np.hypot(*(p0[:, None] - edges[None]).transpose(2, 0, 1)) < 0.02).any(1)
            near1 = (np.hypot(*(p1[:, None] - edges[None]).transpose(2, 0, 1)) < 0.02).any(1)
            for s in np.flatnonzero((near0 | near1) & ~furn):
                if seg_len[s] < t + 0.01:
                    paint(s, 0, ulen[s], 0, WALL_V, DECAL_FRAME)
                    continue
                if near0[s]:
                    paint(s, 0, 5, 0, WALL_V, DECAL_FRAME)
                if near1[s]:
                    paint(s, ulen[s] - 5, ulen[s], 0, WALL_V, DECAL_FRAME)
        # windows on the exterior walls' inner faces; pictures on the other room faces
        bx0, by0, bx1, by1 = bounds[0] + t, bounds[1] + t, bounds[2] - t, bounds[3] - t   # shell lines
        on_shell = ((np.abs(p0[:, 1] - p1[:, 1]) < 1e-9)
                    & ((np.abs(p0[:, 1] - by0) < t) | (np.abs(p0[:, 1] - by1) < t))) | \
                   ((np.abs(p0[:, 0] - p1[:, 0]) < 1e-9)
                    & ((np.abs(p0[:, 0] - bx0) < t) | (np.abs(p0[:, 0] - bx1) < t)))
        for s in np.flatnonzero(wall_face & (seg_len > 1.2)):
            L = seg_len[s] * k
            if on_shell[s]:
                n_win = 1 + int(seg_len[s] > 4.0)
                for j in range(n_win):
                    w = rng.uniform(0.8, 1.4) * k
                    c = (j + 0.5) / n_win * L + rng.uniform(-0.2, 0.2) * k
                    va, vb = rng.uniform(0.8, 1.0) * k, 2.1 * k
                    paint(s, c - w / 2, c + w / 2, va, vb, DECAL_WIN_FRAME)
                    paint(s, c - w / 2 + 2, c + w / 2 - 2, va + 2, vb - 2, DECAL_GLASS_LO)
                    paint(s, c - w / 2 + 2, c + w / 2 - 2, (va + vb) / 2, vb - 2, DECAL_GLASS_HI)
                    paint(s, c - 1, c + 1, va, vb, DECAL_WIN_FRAME)            # mullion
                continue
            n_pic = int(rng.integers(0, 3)) if seg_len[s] < 3.0 else int(rng.integers(1, 4))
            decal[s, DECAL_PIC_FRAME] = frame_rgb[rng.integers(4)] * rng.uniform(0.7, 1.0)
            for j in range(n_pic):
                pw, ph = rng.uniform(0.45, 1.0) * k, rng.uniform(0.4, 0.7) * k
                slot = L / n_pic
                c = (j + 0.5) * slot + rng.uniform(-0.15, 0.15) * slot
                c = np.clip(c, pw / 2 + 6, L - pw / 2 - 6)
                vc = rng.uniform(1.3, 1.65) * k
                lv0 = DECAL_PIC0 + 3 * j
                for q in range(3):
                    decal[s, lv0 + q] = _hsv(rng.random(), rng.uniform(0.3, 0.9), rng.uniform(0.35, 0.95))
                ua, ub, va, vb = int(c - pw / 2), int(c + pw / 2), int(vc - ph / 2), int(vc + ph / 2)
                paint(s, ua, ub, va, vb, DECAL_PIC_FRAME)
                ia, ib, ja, jb = ua + 2, ub - 2, va + 2, vb - 2
                if ib <= ia or jb <= ja:
                    continue
                uu, vv = np.meshgrid(np.arange(ia, ib), np.arange(ja, jb), indexing="ij")
                fu, fv = (uu - ia) / (ib - ia), (vv - ja) / (jb - ja)
                kind = rng.integers(5)
                if kind == 0:
                    q = (fu > rng.uniform(0.3, 0.7)).astype(int)
                elif kind == 1:
                    q = np.minimum((fv * 3).astype(int), 2)
                elif kind == 2:
                    q = ((fu - 0.5) ** 2 + (fv - 0.5) ** 2 < 0.09).astype(int) + 1
                elif kind == 3:
                    q = ((uu - ia) // 4 + (vv - ja) // 4) % 2
                else:
                    q = (fu + fv > 1.0).astype(int) * 2
                atlas[:, u0[s] + ia: u0[s] + ib, ja:jb] = (N_LEVELS + lv0 + q).astype(np.uint8)
        self.atlas = np.ascontiguousarray(atlas)
        self.u0, self.ulen = u0, ulen
        self.walls = walls
        self.decal_rgb = decal.astype(np.float32)
        self.key = ("distinct", int(seed), S)


def _split_at_rooms(walls, rooms):
    """Split axis-aligned segments at the room rectangles' edges that cross them (only rooms whose
    side lies on the segment's line, within 0.15 m). Returns walls (S', 2, 2), parent (S',) index
    of the original segment, offset (S',) m of each piece's start along its parent."""
    out, parent, offset = [], [], []
    rooms = np.asarray(rooms, np.float64).reshape(-1, 4)
    for i, (a, b) in enumerate(np.asarray(walls, np.float64)):
        horiz = abs(a[1] - b[1]) < 1e-9
        ax, fixed = (0, a[1]) if horiz else (1, a[0])
        lo, hi = (rooms[:, 1], rooms[:, 3]) if horiz else (rooms[:, 0], rooms[:, 2])
        near = (np.abs(lo - fixed) < 0.15) | (np.abs(hi - fixed) < 0.15)
        cuts = rooms[near][:, [0, 2]] if horiz else rooms[near][:, [1, 3]]
        u_a, u_b = a[ax], b[ax]
        lo_u, hi_u = min(u_a, u_b), max(u_a, u_b)
        cuts = np.unique(cuts[(cuts > lo_u + 1e-6) & (cuts < hi_u - 1e-6)])
        if abs(a[0] - b[0]) > 1e-9 and abs(a[1] - b[1]) > 1e-9:
            cuts = cuts[:0]                                   # not axis-aligned: keep whole
        cuts = cuts if u_b > u_a else cuts[::-1]
        pts = [a] + [np.where(np.arange(2) == ax, c, a) for c in cuts] + [b]
        for p, q in zip(pts[:-1], pts[1:]):
            out.append([p, q])
            parent.append(i)
            offset.append(float(np.hypot(*(p - a))))
    return (np.asarray(out, np.float64).reshape(-1, 2, 2), np.asarray(parent, np.int64),
            np.asarray(offset, np.float64))


def _floor_materials_names():
    """Names of the distinct homes' floor materials, in `floor_material_pyramids` order."""
    return ("light_oak", "walnut", "grey_boards", "honey_boards", "checker_tiles", "beige_stone",
            "terracotta", "blue_carpet", "burgundy_carpet", "sand_carpet")
