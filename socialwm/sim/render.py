"""Egocentric RGB-D ray-casting renderer and top-down view of the 2D crowd simulator.

The world is 2D: walls are segments of height `wall_height_m`, humans are upright cylinders,
the floor is at height 0 and the ceiling at `wall_height_m`. A pinhole camera at
`camera_height_m` casts one ray per image column against all wall segments and all human
cylinders at once (numpy, W x S and W x N), then each column is filled by perspective:
ceiling, wall, human over wall, floor.

Colour comes from one gather per frame: every pixel gets an index into an RGBA palette that
holds (a) floor / ceiling textures, one mipmap level and distance-shaded copy per distinct row
distance (built per resolution), (b) the scene's walls: (segment, distance bin, texture level)
-> shaded colour (built when the walls change) and (c) the humans: (human, shading bin, band
shoes / trousers / shirt / skin / hair) -> colour (built when their colours change). Wall
textures are tables of palette levels indexed by u = metres along the segment and v = height,
with prefiltered copies chosen per column by distance against aliasing. Floor texels come from
world x, y = robot + per-row distance x per-column ray direction, so motion is visible.

Only numpy is imported at module load; cv2 (fast RGBA -> RGB, drawing) is imported when a
renderer is built or `render_topdown` runs.
"""
from __future__ import annotations

import functools
import math
import time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # type hints only, no import at run time
    from socialwm.sim.config import CameraConfig

__all__ = ["EgoRenderer", "render_topdown", "bench_render", "WALL_TEXTURE_NAMES"]

WALL_TEXTURE_NAMES = ("plain_noise", "bricks", "vertical_panels", "stripes",
                      "wallpaper_dots", "wood_boards", "tiles", "wainscot")

_TEXELS_PER_M = 50.0          # texture resolution on walls, floor and ceiling
_WALL_U = 64                  # wall texture period along the wall: 1.28 m (power of two)
_WALL_V = 128                 # wall texture height: 2.56 m, not periodic
_FLAT_N = 128                 # floor / ceiling texture period: 2.56 m (power of two)
_FLAT_OFFSET_TEXELS = 128 * 64  # keeps floor texel coordinates positive (|x| < 160 m)
_N_LEVELS = 32                # palette levels of a wall texture
_WALL_MIP_SIGMAS = (0.0, 0.9, 1.8, 3.6, 7.2)   # texels; blur per wall mip level
_FLAT_MIPS = 6               # floor / ceiling mipmap levels: sides 128 .. 4 texels
_SHADE_STEP = 0.01           # distance-shading quantum of floor / ceiling rows
_WALL_DIST_BINS = 48          # distance-shading bins of walls (over 0 .. max depth)
_HUMAN_SHADE_BINS = 64        # shading bins of people (hit angle x distance)
_HUMAN_BANDS = (0.05, 0.48, 0.84, 0.96)  # fractions of height: shoes|trousers|shirt|skin|hair
_HEAD_RADIUS_FRAC = 0.42      # head radius / body radius (columns outside: no head)
_SKIN_RGB = np.array([[224, 172, 138], [198, 134, 100], [141, 85, 54], [241, 194, 160]],
                     np.float32)
_HAIR_RGB = np.array([[40, 28, 20], [70, 50, 30], [25, 22, 22], [110, 80, 50]], np.float32)
_TROUSERS_RGB = np.array([[40, 48, 75], [30, 30, 34], [85, 70, 55], [70, 72, 78]], np.float32)
_SHOES_RGB = np.array([25, 22, 20], np.float32)
_LIGHT_DIR = np.array([0.6, 0.8])  # fixed world direction for wall orientation shading


def _distance_shade(dist_m):
    """Mild distance attenuation in (0.5, 1]."""
    return 1.0 / (1.0 + 0.04 * np.asarray(dist_m, np.float64))


# ----------------------------------------------------------------------------------------------
# Procedural textures (deterministic: fixed seeds)
# ----------------------------------------------------------------------------------------------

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
    """(N, N, 3) periodic texture -> list of levels m = 0.._FLAT_MIPS-1 of side N >> m
    (pre-blurred, then block means)."""
    out = [np.asarray(tex, np.float64)]
    n = tex.shape[0]
    for m in range(1, _FLAT_MIPS):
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
def _wall_mip_tables():
    """(8, mips, U, V) uint8 palette levels: every texture at every prefilter level."""
    levels = _wall_level_tables()
    mips = np.stack([np.stack([np.round(np.clip(_blur_wall(t, s), 0, _N_LEVELS - 1))
                               for s in _WALL_MIP_SIGMAS]) for t in levels])
    return mips.transpose(0, 1, 3, 2).astype(np.uint8)


def _wall_level_tables():
    """(8, V, U) float palette levels in [0, 31]. Levels <= 23 darken the base colour,
    levels above blend it toward off-white (mortar, grout, skirting)."""
    rng = np.random.default_rng(12345)
    V, U = _WALL_V, _WALL_U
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
    return np.clip(tabs, 0, _N_LEVELS - 1)


def _level_weights():
    """Palette level -> (base colour gain, off-white blend weight), shape (L,), (L,)."""
    lv = np.arange(_N_LEVELS, dtype=np.float64)
    gain = np.where(lv <= 23, 0.3 + 0.7 * lv / 23.0, 1.0)
    white = np.where(lv <= 23, 0.0, (lv - 23.0) / 8.0)
    return (gain * (1 - white)).astype(np.float32), white.astype(np.float32)


_OFFWHITE_RGBA = np.array([226, 222, 214, 0], np.float32)


@functools.lru_cache(maxsize=1)
def _flat_pyramids():
    """{style: (floor mip levels, ceiling mip levels)} of the floor / ceiling textures."""
    return {style: tuple(_mip_pyramid(t) for t in pair)
            for style, pair in _flat_textures().items()}


def _flat_textures():
    """RGB float tables (N, N, 3), axis 0 = world y texels, axis 1 = world x texels.
    Returns {style: (floor, ceiling)}."""
    rng = np.random.default_rng(6789)
    N = _FLAT_N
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
# Egocentric renderer
# ----------------------------------------------------------------------------------------------

class EgoRenderer:
    """Forward pinhole RGB-D camera on the robot; precomputes everything per resolution."""

    STYLES = ("home", "transfer")

    def __init__(self, cam: "CameraConfig"):
        self.width = W = int(cam.width)
        self.height = H = int(cam.height)
        self.camera_height_m = float(cam.camera_height_m)
        self.wall_height_m = float(cam.wall_height_m)
        self.human_height_m = float(cam.human_height_m)
        self.max_depth_m = float(cam.max_depth_m)
        self.focal_px = f = (W / 2.0) / math.tan(math.radians(float(cam.hfov_deg)) / 2.0)
        k = _TEXELS_PER_M

        # per column: ray (forward 1, left -xc) in the camera frame, so t = optical-axis depth
        self._xc = (np.arange(W) + 0.5 - W / 2.0) / f                    # (W,) float64
        self._ray_norm2 = 1.0 + self._xc ** 2
        self._cols = np.arange(W)
        # per row: offset below the horizon in pixels (row centres)
        below = np.arange(H) + 0.5 - H / 2.0                             # (H,) >0 below horizon
        # wall texture row: v_texels = cam_h*k + row_coef * t
        self._row_coef_k = (-below / f * k).astype(np.float32)[:, None]  # (H, 1)
        # floor / ceiling: distance of each row's hit, clipped to max depth
        with np.errstate(divide="ignore"):
            z = np.where(below > 0, f * self.camera_height_m / below,
                         f * (self.wall_height_m - self.camera_height_m) / -below)
        z = np.where(np.isfinite(z) & (z > 0), z, self.max_depth_m)
        z_row = np.minimum(z, self.max_depth_m)
        self._bg_depth = np.ascontiguousarray(
            np.broadcast_to(z_row.astype(np.float32)[:, None], (H, W)))

        # ----- floor / ceiling part of the palette (static per resolution) -----
        # each floor / ceiling row picks a mipmap level (texture of side 128 >> m, chosen by the
        # pixel footprint in texels) and a distance-shaded copy of it (shade steps of 1 %)
        foot = z_row / f * k * np.sqrt(np.maximum(z_row / self.camera_height_m, 1.0))
        mip = np.clip(np.floor(np.log2(np.maximum(foot, 1e-9)) + 0.3), 0, _FLAT_MIPS - 1)
        mip = mip.astype(int)
        shade_q = np.round(_distance_shade(z_row) / _SHADE_STEP).astype(int)
        is_floor = below > 0
        row_keys = list(zip(is_floor.tolist(), mip.tolist(), shade_q.tolist()))
        flats = _flat_pyramids()
        chunks, self._bg_row_offset = [], {}
        base = 0
        for style in self.STYLES:
            pyramids = flats[style]                               # (floor, ceiling)
            off = {}
            for key in sorted(set(row_keys)):
                fl, m, sq = key
                tex = pyramids[0 if fl else 1][m] * (sq * _SHADE_STEP * (1.0 if fl else 0.97))
                chunks.append(np.round(np.clip(tex, 0, 255)).astype(np.uint8).reshape(-1, 3))
                off[key] = base
                base += chunks[-1].shape[0]
            self._bg_row_offset[style] = np.array([off[kk] for kk in row_keys],
                                                  np.int32)[:, None]     # (H, 1)
        # texel coordinates are computed directly in units of each row's mip level
        self._zk_row = (z_row * k / 2.0 ** mip).astype(np.float32)[:, None]  # (H, 1)
        self._bg_row_scale = (k / 2.0 ** mip)[:, None]                       # (H, 1)
        self._bg_row_side = (_FLAT_N >> mip).astype(np.int32)[:, None]      # side of level m
        self._bg_size = base
        self._bg_chunks = np.concatenate(chunks)
        # palette = [floor / ceiling tables | walls of the current scene | current humans],
        # RGBA rows so that one uint32 gather fetches a pixel (alpha stays 0)
        self._palette = np.zeros((0, 4), np.uint8)
        self._scene_key = self._humans_key = None
        self._wall_pal_size = 0
        try:  # cv2's RGBA -> RGB is the fastest way to a contiguous (H, W, 3) image
            import cv2
            self._cv2 = cv2
        except ImportError:  # pragma: no cover
            self._cv2 = None

        # wall texture tables (8 textures, mips, U, V) of palette levels, flattened
        mips = _wall_mip_tables()
        self._wall_tex = mips.reshape(-1)
        self._n_wall_tex = mips.shape[0]
        self._wall_mip_thresh = np.array(_WALL_MIP_SIGMAS[1:]) * 1.2 * f / k  # metres
        self._wall_texels = np.uint32(round(self.wall_height_m * k))
        # human band (0 shoes, 1 trousers, 2 shirt, 3 skin, 4 hair) of each height texel
        hk = np.arange(_WALL_V) / k / self.human_height_m
        self._band_lut = np.searchsorted(np.array(_HUMAN_BANDS), hk, side="right").astype(
            np.int32)

        # per-column constants of the ray: world direction = [1, xc] @ [[c, s], [s, -c]]
        self._one_xc = np.stack([np.ones(W), self._xc], axis=1)          # (W, 2)
        self._inv_norm2 = 1.0 / self._ray_norm2
        self._inv_norm = np.sqrt(self._inv_norm2)
        self._h2 = H / 2.0 - 0.5              # row coordinate of the horizon (pixel centres)

        # reusable per-pixel buffers
        self._flat_f = np.empty((H, 2 * W), np.float32)
        self._flat_i = np.empty((H, 2 * W), np.int32)
        self._idx = np.empty((H, W), np.int32)
        self._rgba = np.empty((H, W), np.uint32)
        self._wall_v_f = np.empty((H, W), np.float32)
        self._wall_i = np.empty((H, W), np.int32)
        self._wall_lev = np.empty((H, W), np.uint8)
        self._wall_idx = np.empty((H, W), np.int32)
        self._mask = np.empty((H, W), bool)

    # ------------------------------------------------------------------------------------------
    def _set_palette(self, wall_part, human_part):
        """Rebuild the palette buffer from the static floor / ceiling tables and the scene's
        (or humans') dynamic parts; None keeps the current part."""
        old = self._palette
        if wall_part is None:
            wall_part = old[self._bg_size: self._bg_size + self._wall_pal_size, :3]
        if human_part is None:
            human_part = old[self._bg_size + self._wall_pal_size:, :3]
        self._wall_pal_size = len(wall_part)
        pal = np.zeros((self._bg_size + len(wall_part) + len(human_part), 4), np.uint8)
        pal[:, :3] = np.concatenate([self._bg_chunks, wall_part, human_part])
        self._palette = pal
        self._palette_u32 = pal.view(np.uint32).reshape(-1)

    def _prepare_scene(self, walls, wall_texture, wall_rgb):
        """Per-scene constants (cached while walls, textures and colours stay the same):
        segment vectors and the wall palette (segment, distance bin, level) -> RGB."""
        wall_texture = np.asarray(wall_texture, np.int64).reshape(-1)
        wall_rgb = np.asarray(wall_rgb, np.float32).reshape(-1, 3)
        key = (walls.tobytes(), wall_texture.tobytes(), wall_rgb.tobytes())
        if key == self._scene_key:
            return
        S = len(walls)
        p0, e = walls[:, 0], walls[:, 1] - walls[:, 0]
        seg_len = np.hypot(e[:, 0], e[:, 1])
        # G = dirs @ M: columns [cross(d, e) | cross(p0 - o, d) | d . (human - o)]
        self._M_static = np.stack([e[:, 1], -e[:, 0]])                   # (2, S)
        self._p0 = p0.copy()
        # cross(p0 - o, e) = [1, -x, y] @ cross_rows
        self._cross_rows = np.stack([p0[:, 0] * e[:, 1] - p0[:, 1] * e[:, 0], e[:, 1], e[:, 0]])
        self._seg_len_k = seg_len * _TEXELS_PER_M
        self._seg_tex_base = ((wall_texture % self._n_wall_tex) * len(_WALL_MIP_SIGMAS)
                              * (_WALL_V * _WALL_U)).astype(np.int64)
        # palette: base colour x orientation (fixed world light) x distance bin x level
        orient = 0.78 + 0.22 * np.abs(e[:, 1] * _LIGHT_DIR[0] - e[:, 0] * _LIGHT_DIR[1]) \
            / np.maximum(seg_len, 1e-9)
        t_bin = (np.arange(_WALL_DIST_BINS) + 0.5) * (self.max_depth_m / _WALL_DIST_BINS)
        gain = orient[:, None] * _distance_shade(t_bin)[None, :]           # (S, D)
        gain_lv, white_lv = _level_weights()
        pal = (gain[:, :, None, None] * (wall_rgb[:, None, None, :] * gain_lv[:, None]
                                         + _OFFWHITE_RGBA[:3] * white_lv[:, None]))
        self._seg_pal_base = (self._bg_size
                              + np.arange(S) * (_WALL_DIST_BINS * _N_LEVELS)).astype(np.int64)
        self._set_palette(np.round(np.clip(pal, 0, 255)).astype(np.uint8).reshape(-1, 3), None)
        self._scene_key = key
        self._humans_key = None                     # human part moved: rebuild its offsets

    def _prepare_humans(self, human_rgb):
        """Per-episode human palette (human, shading bin, band) -> RGB, cached on colours."""
        human_rgb = np.asarray(human_rgb, np.float32).reshape(-1, 3)
        key = human_rgb.tobytes()
        if key == self._humans_key:
            return
        N = len(human_rgb)
        n_id = np.arange(N) % 4
        bands = np.stack([np.broadcast_to(_SHOES_RGB, (N, 3)), _TROUSERS_RGB[n_id], human_rgb,
                          _SKIN_RGB[n_id], _HAIR_RGB[n_id]], axis=1)        # (N, 5, 3)
        gains = (np.arange(_HUMAN_SHADE_BINS) + 0.5) / _HUMAN_SHADE_BINS
        pal = gains[None, :, None, None] * bands[:, None]                  # (N, G, 5, 3)
        self._set_palette(None, np.round(np.clip(pal, 0, 255)).astype(np.uint8).reshape(-1, 3))
        self._human_pal_base = self._bg_size + self._wall_pal_size
        self._humans_key = key

    def render(self, walls, wall_texture, wall_rgb, robot_pose, humans_xy, human_rgb,
               style="home", human_radius_m=0.3):
        """walls (S,2,2) m; wall_texture (S,) int in 0..7; wall_rgb (S,3) uint8;
        robot_pose (3,) x, y, yaw (rad, CCW from +x); humans_xy (N,2) m; human_rgb (N,3) uint8;
        style 'home' | 'transfer' (floor and ceiling look).
        Returns rgb (H,W,3) uint8 and depth (H,W) float32 m along the optical axis
        (max_depth_m where no wall is hit; floor / ceiling depth clipped to max_depth_m)."""
        H, W = self.height, self.width
        k = _TEXELS_PER_M
        f = self.focal_px
        max_d = self.max_depth_m
        x, y, yaw = float(robot_pose[0]), float(robot_pose[1]), float(robot_pose[2])
        c, s = math.cos(yaw), math.sin(yaw)
        cols = self._cols
        row_offset = self._bg_row_offset[style]
        walls = np.asarray(walls, np.float64).reshape(-1, 2, 2)
        humans_xy = np.asarray(humans_xy, np.float64).reshape(-1, 2)
        S, N = len(walls), len(humans_xy)
        self._prepare_scene(walls, wall_texture, wall_rgb)
        if N:
            self._prepare_humans(human_rgb)

        # ---------------- one matmul: rays x (walls, humans) --------------------------------
        dirs = self._one_xc @ np.array([[c, s], [s, -c]])                 # (W, 2) world
        M = np.empty((2, 2 * S + N))
        M[:, :S] = self._M_static
        np.subtract(y, self._p0[:, 1], out=M[0, S:2 * S])
        np.subtract(self._p0[:, 0], x, out=M[1, S:2 * S])
        if N:
            np.subtract(humans_xy.T, ((x,), (y,)), out=M[:, 2 * S:])
        G = dirs @ M                                                       # (W, 2S + N)

        hit_any = False
        if S:
            cross_we = np.array([1.0, -x, y]) @ self._cross_rows            # (S,)
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / G[:, :S]
                t = cross_we * inv                                 # depth of the hit
                sp = G[:, S:2 * S] * inv                           # position on the segment
            ok = t > 1e-6
            ok &= sp >= 0.0
            ok &= sp <= 1.0
            t = np.where(ok, t, np.inf)
            seg = np.argmin(t, axis=1)
            t_wall = t[cols, seg]
            t_min = float(t_wall.min())
            hit_any = t_min < np.inf
        if hit_any:
            t_wall_c = np.minimum(t_wall, max_d)                   # inf (no wall) -> max
            t_far = float(t_wall.max())                            # inf if a column misses
            t_max = min(t_far, max_d)
            # rows holding wall somewhere / floor or ceiling somewhere (one row of slack: pixel
            # masks below come from texel heights)
            top_near = math.ceil(self._h2 - f * (self.wall_height_m - self.camera_height_m)
                                 / t_min)
            bot_near = math.ceil(self._h2 + f * self.camera_height_m / t_min)
            wall_r0, wall_r1 = max(top_near - 1, 0), min(bot_near + 1, H)
            bg_ranges = [(0, H)]
            if t_far < np.inf:
                top_far = math.ceil(self._h2 - f * (self.wall_height_m - self.camera_height_m)
                                    / t_max)
                bot_far = math.ceil(self._h2 + f * self.camera_height_m / t_max)
                if top_far + 1 < bot_far - 1:
                    bg_ranges = [(0, min(max(top_far + 1, 0), H)),
                                 (max(min(bot_far - 1, H), 0), H)]
        else:
            t_wall = np.full(W, np.inf)
            bg_ranges = [(0, H)]

        # ---------------- background: floor and ceiling texels from per-row distances -------
        idx = self._idx
        dirs_k = dirs.T.astype(np.float32).reshape(-1)             # (2W,) x dirs | y dirs
        offs = (np.multiply.outer(self._bg_row_scale[:, 0], (x, y))
                + _FLAT_OFFSET_TEXELS).astype(np.float32)[:, :, None]       # (H, 2, 1)
        for r0, r1 in bg_ranges:
            if r1 <= r0:
                continue
            flat_f, flat_i, bg = self._flat_f[r0:r1], self._flat_i[r0:r1], idx[r0:r1]
            side = self._bg_row_side[r0:r1]
            np.multiply(self._zk_row[r0:r1], dirs_k, out=flat_f)
            np.add(flat_f.reshape(r1 - r0, 2, W), offs[r0:r1], out=flat_f.reshape(r1 - r0, 2, W))
            flat_i[...] = flat_f
            flat_i &= side - 1                                     # texel of the row's mip level
            np.multiply(flat_i[:, W:], side, out=bg)
            bg += flat_i[:, :W]
            bg += row_offset[r0:r1]

        # ---------------- wall pixels -------------------------------------------------------
        depth = self._bg_depth.copy()
        if hit_any and wall_r1 > wall_r0:
            # texture column (u: metres along the segment) and mip level by distance
            iu = (sp[cols, seg] * self._seg_len_k[seg]).astype(np.int64)
            iu &= _WALL_U - 1
            col_base = self._seg_tex_base[seg] + iu * _WALL_V
            col_base += np.searchsorted(self._wall_mip_thresh, t_wall_c) * (_WALL_V * _WALL_U)
            # palette row of (segment, distance bin)
            d_bin = (t_wall_c * (_WALL_DIST_BINS / max_d)).astype(np.int64)
            np.minimum(d_bin, _WALL_DIST_BINS - 1, out=d_bin)
            col_pal = (self._seg_pal_base[seg] + d_bin * _N_LEVELS).astype(np.int32)
            col_add = np.where(t_wall < np.inf, self.camera_height_m * k, -1e6).astype(
                np.float32)
            t32 = t_wall_c.astype(np.float32)

            r0, r1 = wall_r0, wall_r1
            vf, wi = self._wall_v_f[r0:r1], self._wall_i[r0:r1]
            wlev, widx, mask = self._wall_lev[r0:r1], self._wall_idx[r0:r1], self._mask[r0:r1]
            # height of each pixel on its column's wall, in texels (-1e6: no wall in column)
            np.multiply(self._row_coef_k[r0:r1], t32, out=vf)
            vf += col_add
            wi[...] = vf
            np.less(wi.view(np.uint32), self._wall_texels, out=mask)   # 0 <= v < wall top
            wi &= _WALL_V - 1                 # texture repeats above 2.56 m
            wi += col_base.astype(np.int32)
            self._wall_tex.take(wi, out=wlev)
            np.add(wlev, col_pal, out=widx)
            np.copyto(idx[r0:r1], widx, where=mask)
            np.copyto(depth[r0:r1], t32, where=mask)

        # ---------------- humans: W x N ray-circle intersection -----------------------------
        if N:
            R = float(human_radius_m)
            bq = G[:, 2 * S:]                                      # d . (centre - o)  (W, N)
            rel = M[:, 2 * S:]
            cc = rel[0] * rel[0] + rel[1] * rel[1] - R * R         # (N,) > 0: camera outside
            disc = bq * bq
            disc -= np.multiply.outer(self._ray_norm2, cc)
            sq = np.sqrt(np.maximum(disc, 0.0))
            th = bq - sq
            th *= self._inv_norm2[:, None]
            ok = disc > 0
            ok &= th > np.where(cc > 0, 1e-6, np.inf)
            th = np.where(ok, th, np.inf)
            who = np.argmin(th, axis=1)
            t_h = th[cols, who]
            vis = t_h < t_wall
            if vis.any():
                vcols = np.flatnonzero(vis)
                c0, c1 = int(vcols[0]), int(vcols[-1]) + 1
                sl = slice(c0, c1)
                vis_c = vis[sl]
                t_hc = np.where(vis_c, t_h[sl], max_d)
                who_c = who[sl]
                cos_in = sq[cols[sl], who_c] * (self._inv_norm[sl] / R)
                hh = self.human_height_m
                # head and hair only within the head radius around the body axis
                limit = np.where(cos_in * cos_in > 1.0 - _HEAD_RADIUS_FRAC ** 2,
                                 round(hh * k), round(_HUMAN_BANDS[2] * hh * k))
                limit = np.where(vis_c, limit, 0).astype(np.uint32)
                # palette row of (human, shading bin by hit angle and distance)
                gain = (0.45 + 0.55 * cos_in) / (1.0 + 0.04 * t_hc)
                g_bin = np.minimum((gain * _HUMAN_SHADE_BINS).astype(np.int64),
                                   _HUMAN_SHADE_BINS - 1)
                col_pal = (self._human_pal_base
                           + (who_c * _HUMAN_SHADE_BINS + g_bin) * 5).astype(np.int32)
                # pixel rows covered: the body's vertical span at the nearest hit
                t_near = float(t_h[vcols].min())
                r0 = max(math.ceil(self._h2 - f * (hh - self.camera_height_m) / t_near) - 1, 0)
                r1 = min(math.ceil(self._h2 + f * self.camera_height_m / t_near) + 1, H)
                t32 = t_hc.astype(np.float32)
                hv = self._row_coef_k[r0:r1] * t32
                hv += np.float32(self.camera_height_m * k)
                hi = hv.astype(np.int32)                            # height texel
                hmask = hi.view(np.uint32) < limit
                hi &= _WALL_V - 1
                h_idx = self._band_lut.take(hi)
                h_idx += col_pal
                np.copyto(idx[r0:r1, sl], h_idx, where=hmask)
                np.copyto(depth[r0:r1, sl], t32, where=hmask)

        self._palette_u32.take(idx, out=self._rgba)
        rgba = self._rgba.view(np.uint8).reshape(H, W, 4)
        if self._cv2 is not None:
            rgb = self._cv2.cvtColor(rgba, self._cv2.COLOR_RGBA2RGB)
        else:  # pragma: no cover
            rgb = np.ascontiguousarray(rgba[..., :3])
        return rgb, depth


# ----------------------------------------------------------------------------------------------
# Top-down view
# ----------------------------------------------------------------------------------------------

def render_topdown(walls, robot_pose, humans_xy, goal_xy, route=None, trail=None, px_per_m=20,
                   bounds=None, human_radius_m=0.3, robot_radius_m=0.25, safety_radius_m=None):
    """(H,W,3) uint8 RGB top-down view, y axis up. bounds (xmin, ymin, xmax, ymax) m; default:
    the walls' bounding box plus 0.5 m. route / trail: (K,2) m polylines."""
    import cv2

    walls = np.asarray(walls, np.float64).reshape(-1, 2, 2)
    humans_xy = np.asarray(humans_xy, np.float64).reshape(-1, 2)
    if bounds is None:
        pts = [walls.reshape(-1, 2), np.asarray(robot_pose, np.float64)[None, :2],
               np.asarray(goal_xy, np.float64).reshape(-1, 2), humans_xy]
        pts = np.concatenate([p for p in pts if len(p)])
        lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5
        bounds = (lo[0], lo[1], hi[0], hi[1])
    xmin, ymin, xmax, ymax = map(float, bounds)
    ppm = float(px_per_m)
    w_px = max(1, int(math.ceil((xmax - xmin) * ppm)))
    h_px = max(1, int(math.ceil((ymax - ymin) * ppm)))
    img = np.full((h_px, w_px, 3), 255, np.uint8)
    SH = 4                      # cv2 sub-pixel bits
    scale = float(1 << SH)

    def to_px(p):
        p = np.asarray(p, np.float64).reshape(-1, 2)
        col = (p[:, 0] - xmin) * ppm
        row = (ymax - p[:, 1]) * ppm
        return np.round(np.stack([col, row], axis=1) * scale).astype(np.int32)

    def rad(r_m):
        return max(1, int(round(r_m * ppm * scale)))

    if route is not None and len(route) > 1:
        cv2.polylines(img, [to_px(route)], False, (120, 170, 255), 1, cv2.LINE_AA, SH)
    if trail is not None and len(trail) > 1:
        cv2.polylines(img, [to_px(trail)], False, (40, 90, 200), 2, cv2.LINE_AA, SH)
    for seg in walls:
        p = to_px(seg)
        cv2.line(img, tuple(p[0]), tuple(p[1]), (30, 30, 30), 2, cv2.LINE_AA, SH)
    g = to_px(goal_xy)[0]
    cv2.drawMarker(img, (int(g[0] / scale), int(g[1] / scale)), (0, 160, 0),
                   cv2.MARKER_STAR, max(6, int(0.5 * ppm)), 2)
    for h in to_px(humans_xy) if len(humans_xy) else []:
        if safety_radius_m is not None:
            cv2.circle(img, tuple(h), rad(safety_radius_m), (240, 150, 150), 1, cv2.LINE_AA, SH)
        cv2.circle(img, tuple(h), rad(human_radius_m), (220, 40, 40), -1, cv2.LINE_AA, SH)
    x, y, yaw = map(float, robot_pose[:3])
    r = to_px([x, y])[0]
    tip = to_px([x + 1.6 * robot_radius_m * math.cos(yaw), y + 1.6 * robot_radius_m * math.sin(yaw)])[0]
    cv2.circle(img, tuple(r), rad(robot_radius_m), (40, 90, 220), -1, cv2.LINE_AA, SH)
    cv2.line(img, tuple(r), tuple(tip), (10, 20, 80), 2, cv2.LINE_AA, SH)
    return img


# ----------------------------------------------------------------------------------------------
# Benchmark and demo scene
# ----------------------------------------------------------------------------------------------

def demo_scene(n_humans=6):
    """A two-room flat with a doorway, corridor and furniture boxes (~40 wall segments).
    Returns walls (S,2,2), wall_texture (S,), wall_rgb (S,3), humans_xy (n,2), human_rgb (n,3)."""
    segs = []

    def box(x0, y0, x1, y1):
        segs.extend([((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)),
                     ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))])

    # outer walls 12 x 8, split into 2 m pieces as a generator would
    for xs in range(0, 12, 2):
        segs.append(((xs, 0), (xs + 2, 0)))
        segs.append(((xs + 2, 8), (xs, 8)))
    for ys in range(0, 8, 2):
        segs.append(((0, ys + 2), (0, ys)))
        segs.append(((12, ys), (12, ys + 2)))
    # interior wall at x = 6 with a 1 m doorway at y in [3.5, 4.5]
    segs += [((6, 0), (6, 3.5)), ((6, 4.5), (6, 8))]
    segs += [((6, 3.5), (6.1, 3.5)), ((6, 4.5), (6.1, 4.5))]
    segs += [((6.1, 0), (6.1, 3.5)), ((6.1, 4.5), (6.1, 8))]
    box(2.0, 6.2, 3.6, 7.2)      # cupboard
    box(9.0, 1.0, 10.0, 1.8)     # table
    box(8.5, 5.5, 9.3, 6.3)      # shelf
    box(3.5, 1.0, 4.1, 1.6)      # column
    walls = np.array(segs, np.float64)
    S = len(walls)
    wall_texture = (np.arange(S) // 4) % 8
    palette = np.array([[200, 190, 170], [170, 80, 60], [150, 160, 175], [190, 200, 160],
                        [210, 180, 140], [140, 110, 80], [180, 200, 210], [205, 195, 185]],
                       np.uint8)
    wall_rgb = palette[wall_texture]
    humans = np.array([[4.0, 4.2], [8.2, 3.6], [3.0, 2.6], [9.5, 6.8], [7.5, 2.0],
                       [10.5, 4.5]])[:n_humans]
    human_rgb = np.array([[200, 40, 40], [40, 110, 200], [230, 180, 40], [60, 150, 70],
                          [150, 60, 160], [240, 240, 235]], np.uint8)[:n_humans]
    return walls, wall_texture, wall_rgb, humans, human_rgb


def bench_render(width, height, n_frames=500):
    """Time EgoRenderer.render on the demo scene (42 walls, 6 humans) in this process, with
    BLAS / OpenMP / cv2 pools limited to one thread. The robot walks and turns so the image
    changes every frame; styles alternate. Returns {'width', 'height', 'n_frames', 'n_walls',
    'n_humans', 'frames_per_s' (wall clock, perf_counter), 'cpu_frames_per_s' (process CPU
    time: robust to other jobs on a shared machine), 'ms_per_frame'}."""
    from contextlib import nullcontext
    from types import SimpleNamespace

    try:
        from socialwm.sim.config import CameraConfig as _Cam
        cam = _Cam(width=int(width), height=int(height))
    except ImportError:  # stand-in with the same fields
        cam = SimpleNamespace(width=int(width), height=int(height), hfov_deg=90.0,
                              camera_height_m=1.0, wall_height_m=2.5, human_height_m=1.75,
                              max_depth_m=20.0)
    try:
        from threadpoolctl import threadpool_limits
        limit = threadpool_limits(1)
    except ImportError:  # pragma: no cover
        limit = nullcontext()
    ren = EgoRenderer(cam)
    cv2 = ren._cv2
    cv2_threads = cv2.getNumThreads() if cv2 is not None else None
    if cv2 is not None:
        cv2.setNumThreads(1)
    try:
        with limit:
            walls, tex, rgb, humans, hrgb = demo_scene(6)
            i = np.arange(n_frames)
            poses = np.stack([1.5 + (0.004 * i) % 3.0, 4.0 + 0.5 * np.sin(0.01 * i), 0.013 * i],
                             axis=1)
            for j in range(min(20, n_frames)):
                ren.render(walls, tex, rgb, poses[j], humans, hrgb)
            t0, c0 = time.perf_counter(), time.process_time()
            for j in range(n_frames):
                ren.render(walls, tex, rgb, poses[j], humans, hrgb,
                           style="home" if j % 2 else "transfer")
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
    finally:
        if cv2 is not None:
            cv2.setNumThreads(cv2_threads)
    return {"width": int(width), "height": int(height), "n_frames": int(n_frames),
            "n_walls": int(len(walls)), "n_humans": int(len(humans)),
            "frames_per_s": n_frames / dt, "cpu_frames_per_s": n_frames / max(dc, 1e-9),
            "ms_per_frame": 1000.0 * dt / n_frames}


if __name__ == "__main__":
    for wh in (128, 224):
        print(bench_render(wh, wh))
