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

