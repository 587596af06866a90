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
textures (`socialwm.sim.textures`) are tables of palette levels indexed by u = metres along the
segment and v = height, with prefiltered copies chosen per column by distance against aliasing.
Floor texels come from world x, y = robot + per-row distance x per-column ray direction, so
motion is visible.

Only numpy is imported at module load; cv2 (fast RGBA -> RGB, drawing) is imported when a
renderer is built or `render_topdown` runs.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from socialwm.sim.textures import (
    FLAT_MIPS,
    FLAT_N,
    N_DECAL,
    N_LEVELS,
    OFFWHITE_RGB,
    ROOM_GRID_RES_M,
    TEXELS_PER_M,
    WALL_MIP_SIGMAS,
    WALL_U,
    WALL_V,
    flat_pyramids,
    floor_material_pyramids,
    level_weights,
    wall_mip_tables,
)

if TYPE_CHECKING:  # type hints only, no import at run time
    from socialwm.sim.config import CameraConfig

__all__ = ["EgoRenderer", "render_topdown"]

_FLAT_OFFSET_TEXELS = 128 * 64  # keeps floor texel coordinates positive (|x| < 160 m)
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
        k = TEXELS_PER_M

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
        mip = np.clip(np.floor(np.log2(np.maximum(foot, 1e-9)) + 0.3), 0, FLAT_MIPS - 1)
        mip = mip.astype(int)
        shade_q = np.round(_distance_shade(z_row) / _SHADE_STEP).astype(int)
        is_floor = below > 0
        row_keys = list(zip(is_floor.tolist(), mip.tolist(), shade_q.tolist()))
        flats = flat_pyramids()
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
        self._bg_row_side = (FLAT_N >> mip).astype(np.int32)[:, None]      # side of level m
        self._bg_size = base
        self._bg_chunks = np.concatenate(chunks)
        self._row_keys, self._is_floor_row = row_keys, is_floor
        self._first_floor_row = int(np.argmax(is_floor)) if is_floor.any() else H
        self._zc_row = (z_row / ROOM_GRID_RES_M).astype(np.float32)[:, None]   # (H, 1)
        self._mat_block = None            # floor materials of distinct homes: built when first used
        # palette = [floor / ceiling tables | walls of the current scene | current humans],
        # RGBA rows so that one uint32 gather fetches a pixel (alpha stays 0)
        self._palette = np.zeros((0, 4), np.uint8)
        self._palette_buf = None
        self._scene_key = self._humans_key = None
        self._appearance = None
        self._wall_pal_size = 0
        try:  # cv2's RGBA -> RGB is the fastest way to a contiguous (H, W, 3) image
            import cv2
            self._cv2 = cv2
        except ImportError:  # pragma: no cover
            self._cv2 = None

        # wall texture tables (8 textures, mips, U, V) of palette levels, flattened
        mips = wall_mip_tables()
        self._wall_tex = mips.reshape(-1)
        self._n_wall_tex = mips.shape[0]
        self._wall_mip_thresh = np.array(WALL_MIP_SIGMAS[1:]) * 1.2 * f / k  # metres
        self._wall_texels = np.uint32(round(self.wall_height_m * k))
        # human band (0 shoes, 1 trousers, 2 shirt, 3 skin, 4 hair) of each height texel
        hk = np.arange(WALL_V) / k / self.human_height_m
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
        """Write the scene's (or humans') dynamic parts after the static floor / ceiling tables;
        None keeps the current part. The buffer keeps spare room, so the static part is copied
        only when the buffer grows."""
        bg, old = self._bg_size, self._palette
        if wall_part is None:
            wall_part = old[bg: bg + self._wall_pal_size, :3].copy()
        if human_part is None:
            human_part = old[bg + self._wall_pal_size:, :3].copy()
        n = bg + len(wall_part) + len(human_part)
        buf = self._palette_buf
        if buf is None or len(buf) < n:
            buf = np.zeros((bg + 2 * (n - bg) + 1024, 4), np.uint8)
            buf[:bg, :3] = self._bg_chunks
            self._palette_buf = buf
        self._wall_pal_size = len(wall_part)
        buf[bg: bg + len(wall_part), :3] = wall_part
        buf[bg + len(wall_part): n, :3] = human_part
        self._palette = buf[:n]
        self._palette_u32 = buf.view(np.uint32).reshape(-1)[:n]

    def _ensure_floor_materials(self):
        """Append the distinct homes' floor materials to the floor / ceiling palette, one block per
        material with the floor rows' keys of the 'home' block in the same order (so material m of
        a row is at the row's material-0 offset + m x block)."""
        if self._mat_block is not None:
            return
        chunks, off, base = [], {}, self._bg_size
        for m, pyr in enumerate(floor_material_pyramids()):
            for key in sorted(set(kk for kk in self._row_keys if kk[0])):
                _, mip, sq = key
                tex = pyr[mip] * (sq * _SHADE_STEP)
                chunks.append(np.round(np.clip(tex, 0, 255)).astype(np.uint8).reshape(-1, 3))
                if m == 0:
                    off[key] = base
                base += chunks[-1].shape[0]
            if m == 0:
                block = base - self._bg_size
        home = self._bg_row_offset["home"][:, 0]
        self._bg_row_offset["distinct"] = np.array(
            [off[kk] if kk[0] else home[r] for r, kk in enumerate(self._row_keys)], np.int32)[:, None]
        self._bg_chunks = np.concatenate([self._bg_chunks] + chunks)
        self._bg_size = base
        self._mat_block = block
        self._palette = np.zeros((0, 4), np.uint8)
        self._palette_buf = None
        self._wall_pal_size = 0
        self._scene_key = self._humans_key = None

    def _prepare_scene(self, walls, wall_texture, wall_rgb, appearance=None):
        """Per-scene constants (cached while walls, textures and colours stay the same):
        segment vectors and the wall palette (segment, distance bin, level) -> RGB."""
        wall_texture = np.asarray(wall_texture, np.int64).reshape(-1)
        wall_rgb = np.asarray(wall_rgb, np.float32).reshape(-1, 3)
        if appearance is not None:
            self._ensure_floor_materials()
            wall_texture = appearance.wall_texture
            wall_rgb = np.asarray(appearance.wall_rgb, np.float32)
        key = (walls.tobytes(), wall_texture.tobytes(), wall_rgb.tobytes(),
               None if appearance is None else appearance.key)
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
        self._seg_len_k = seg_len * TEXELS_PER_M
        self._seg_tex_base = ((wall_texture % self._n_wall_tex) * len(WALL_MIP_SIGMAS)
                              * (WALL_V * WALL_U)).astype(np.int64)
        # palette: base colour x orientation (fixed world light) x distance bin x level
        orient = 0.78 + 0.22 * np.abs(e[:, 1] * _LIGHT_DIR[0] - e[:, 0] * _LIGHT_DIR[1]) \
            / np.maximum(seg_len, 1e-9)
        t_bin = (np.arange(_WALL_DIST_BINS) + 0.5) * (self.max_depth_m / _WALL_DIST_BINS)
        gain = orient[:, None] * _distance_shade(t_bin)[None, :]           # (S, D)
        gain_lv, white_lv = level_weights()
        self._appearance = appearance
        self._n_pal_levels = N_LEVELS
        if appearance is None:
            pal = (gain[:, :, None, None] * (wall_rgb[:, None, None, :] * gain_lv[:, None]
                                             + OFFWHITE_RGB * white_lv[:, None]))
            pal = np.round(np.clip(pal, 0, 255)).astype(np.uint8)
        else:                               # decal levels: the segment's own colours
            base = np.concatenate([wall_rgb[:, None, :] * gain_lv[:, None] + OFFWHITE_RGB * white_lv[:, None],
                                   appearance.decal_rgb], axis=1)                  # (S, L, 3)
            pal = gain.astype(np.float32)[:, :, None, None] * base[:, None]
            pal += 0.5
            np.clip(pal, 0, 255, out=pal)
            pal = pal.astype(np.uint8)
            self._n_pal_levels = N_LEVELS + N_DECAL
            self._atlas = appearance.atlas.reshape(-1)
            self._atlas_mip_stride = appearance.atlas.shape[1] * WALL_V
            self._seg_u0v = (appearance.u0 * WALL_V).astype(np.int64)
            self._seg_umax = (appearance.ulen - 1).astype(np.int64)
            g = appearance.floor_grid
            self._floor_grid = g.reshape(-1).astype(np.int32) * np.int32(self._mat_block)
            self._grid_nx, self._grid_ny = g.shape[1], g.shape[0]
            self._grid_origin = appearance.grid_origin
        self._seg_pal_base = (self._bg_size
                              + np.arange(S) * (_WALL_DIST_BINS * self._n_pal_levels)).astype(np.int64)
        self._set_palette(pal.reshape(-1, 3), None)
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
               style="home", human_radius_m=0.3, appearance=None):
        """walls (S,2,2) m; wall_texture (S,) int in 0..7; wall_rgb (S,3) uint8;
        robot_pose (3,) x, y, yaw (rad, CCW from +x); humans_xy (N,2) m; human_rgb (N,3) uint8;
        style 'home' | 'transfer' (floor and ceiling look); appearance: a distinct home's
        `textures.HomeAppearance` (`scene.scene_appearance`; its walls, the same lines split at
        room edges, replace walls, wall_texture and wall_rgb, and its floors the home floor) or None.
        Returns rgb (H,W,3) uint8 and depth (H,W) float32 m along the optical axis
        (max_depth_m where no wall is hit; floor / ceiling depth clipped to max_depth_m)."""
        x, y, yaw = float(robot_pose[0]), float(robot_pose[1]), float(robot_pose[2])
        walls = np.asarray(walls if appearance is None else appearance.walls, np.float64).reshape(-1, 2, 2)
        humans_xy = np.asarray(humans_xy, np.float64).reshape(-1, 2)
        S, N = len(walls), len(humans_xy)
        self._prepare_scene(walls, wall_texture, wall_rgb, appearance)
        row_offset = self._bg_row_offset["distinct" if appearance is not None else style]
        if N:
            self._prepare_humans(human_rgb)
        dirs, M, G = self._ray_products(x, y, yaw, humans_xy, S)
        t_wall, seg, sp_hit, wall_rows, bg_ranges = self._wall_hits(x, y, G, S)
        self._draw_floor_and_ceiling(x, y, dirs, bg_ranges, row_offset)
        depth = self._bg_depth.copy()
        if wall_rows is not None and wall_rows[1] > wall_rows[0]:
            self._draw_walls(t_wall, seg, sp_hit, wall_rows, depth)
        if N:
            self._draw_humans(G[:, 2 * S:], M[:, 2 * S:], t_wall, float(human_radius_m), depth)
        return self._to_rgb(), depth

    def _ray_products(self, x, y, yaw, humans_xy, S):
        """One matmul, rays x (walls, humans): world ray directions dirs (W, 2), the scene matrix M
        (2, 2S + N) and G = dirs @ M, columns [cross(d, e) | cross(p0 - o, d) | d . (human - o)]."""
        c, s = math.cos(yaw), math.sin(yaw)
        dirs = self._one_xc @ np.array([[c, s], [s, -c]])                 # (W, 2) world
        M = np.empty((2, 2 * S + len(humans_xy)))
        M[:, :S] = self._M_static
        np.subtract(y, self._p0[:, 1], out=M[0, S:2 * S])
        np.subtract(self._p0[:, 0], x, out=M[1, S:2 * S])
        if len(humans_xy):
            np.subtract(humans_xy.T, ((x,), (y,)), out=M[:, 2 * S:])
        return dirs, M, dirs @ M                                           # G: (W, 2S + N)

    def _wall_hits(self, x, y, G, S):
        """The nearest wall of each column: depth t_wall (W,) m (inf: none), its segment seg (W,) and
        the hit's position sp_hit (W,) in [0, 1] along it; the rows that can hold wall (r0, r1), None
        without any hit; the row ranges [(r0, r1), ...] that can hold floor or ceiling."""
        H, W = self.height, self.width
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
            t_wall = t[self._cols, seg]
            t_min = float(t_wall.min())
            if t_min < np.inf:
                wall_rows, bg_ranges = self._wall_rows(t_min, float(t_wall.max()))
                return t_wall, seg, sp[self._cols, seg], wall_rows, bg_ranges
        return np.full(W, np.inf), None, None, None, [(0, H)]

    def _wall_rows(self, t_min, t_far):
        """Rows holding wall somewhere (r0, r1) and row ranges holding floor or ceiling somewhere,
        from the nearest and farthest wall depth (t_far inf: some column sees no wall). One row of
        slack: the pixel masks come from texel heights."""
        H, f = self.height, self.focal_px
        above_m, below_m = self.wall_height_m - self.camera_height_m, self.camera_height_m
        top_near = math.ceil(self._h2 - f * above_m / t_min)
        bot_near = math.ceil(self._h2 + f * below_m / t_min)
        wall_rows = (max(top_near - 1, 0), min(bot_near + 1, H))
        bg_ranges = [(0, H)]
        if t_far < np.inf:
            t_max = min(t_far, self.max_depth_m)
            top_far = math.ceil(self._h2 - f * above_m / t_max)
            bot_far = math.ceil(self._h2 + f * below_m / t_max)
            if top_far + 1 < bot_far - 1:
                bg_ranges = [(0, min(max(top_far + 1, 0), H)), (max(min(bot_far - 1, H), 0), H)]
        return wall_rows, bg_ranges

    def _draw_floor_and_ceiling(self, x, y, dirs, bg_ranges, row_offset):
        """Palette indices of floor and ceiling texels in bg_ranges' rows, from per-row distances:
        world texel = robot + row distance x column ray direction, in the row's mip level."""
        W, idx = self.width, self._idx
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
            if self._appearance is not None and r1 > self._first_floor_row:
                self._add_floor_material(x, y, dirs_k, max(r0, self._first_floor_row), r1)

    def _add_floor_material(self, x, y, dirs_k, r0, r1):
        """Floor rows r0..r1 of a distinct home: add each pixel's room floor material block,
        looked up in the scene's ROOM_GRID_RES_M grid at the pixel's world point."""
        W = self.width
        gx, gy = self._grid_origin
        cf, ci = self._flat_f[r0:r1], self._flat_i[r0:r1]
        np.multiply(self._zc_row[r0:r1], dirs_k, out=cf)
        cf3 = cf.reshape(r1 - r0, 2, W)
        cf3 += np.array([[(x - gx) / ROOM_GRID_RES_M], [(y - gy) / ROOM_GRID_RES_M]], np.float32)
        ci[...] = cf
        cu = ci.view(np.uint32)                 # negative -> huge, so one minimum clamps both ends
        np.minimum(cu[:, :W], self._grid_nx - 1, out=cu[:, :W])
        np.minimum(cu[:, W:], self._grid_ny - 1, out=cu[:, W:])
        cell = self._wall_i[r0:r1]
        np.multiply(ci[:, W:], self._grid_nx, out=cell)
        cell += ci[:, :W]
        self._idx[r0:r1] += self._floor_grid.take(cell)

    def _draw_walls(self, t_wall, seg, sp_hit, wall_rows, depth):
        """Palette indices and depth of the wall pixels: texture column u (metres along the segment),
        mip level and shading bin by distance, texel row v by the pixel's height on the wall."""
        k, max_d, idx = TEXELS_PER_M, self.max_depth_m, self._idx
        t_wall_c = np.minimum(t_wall, max_d)                       # inf (no wall) -> max
        iu = (sp_hit * self._seg_len_k[seg]).astype(np.int64)
        mip = np.searchsorted(self._wall_mip_thresh, t_wall_c)
        if self._appearance is None:
            iu &= WALL_U - 1
            col_base = self._seg_tex_base[seg] + iu * WALL_V
            col_base += mip * (WALL_V * WALL_U)
            wall_tex = self._wall_tex
        else:                                  # the segment's own atlas strip, not repeating
            np.clip(iu, 0, self._seg_umax[seg], out=iu)     # columns without a hit: any texel
            col_base = self._seg_u0v[seg] + iu * WALL_V
            col_base += mip * self._atlas_mip_stride
            wall_tex = self._atlas
        # palette row of (segment, distance bin)
        d_bin = (t_wall_c * (_WALL_DIST_BINS / max_d)).astype(np.int64)
        np.minimum(d_bin, _WALL_DIST_BINS - 1, out=d_bin)
        col_pal = (self._seg_pal_base[seg] + d_bin * self._n_pal_levels).astype(np.int32)
        col_add = np.where(t_wall < np.inf, self.camera_height_m * k, -1e6).astype(np.float32)
        t32 = t_wall_c.astype(np.float32)

        r0, r1 = wall_rows
        vf, wi = self._wall_v_f[r0:r1], self._wall_i[r0:r1]
        wlev, widx, mask = self._wall_lev[r0:r1], self._wall_idx[r0:r1], self._mask[r0:r1]
        # height of each pixel on its column's wall, in texels (-1e6: no wall in column)
        np.multiply(self._row_coef_k[r0:r1], t32, out=vf)
        vf += col_add
        wi[...] = vf
        np.less(wi.view(np.uint32), self._wall_texels, out=mask)   # 0 <= v < wall top
        wi &= WALL_V - 1                  # texture repeats above 2.56 m
        wi += col_base.astype(np.int32)
        wall_tex.take(wi, out=wlev)
        np.add(wlev, col_pal, out=widx)
        np.copyto(idx[r0:r1], widx, where=mask)
        np.copyto(depth[r0:r1], t32, where=mask)

    def _draw_humans(self, bq, rel, t_wall, R, depth):
        """Palette indices and depth of the people in front of the walls: W x N ray-circle
        intersection (bq = d . (centre - o) (W, N), rel = centre - o (2, N), radius R m), bands by
        height, shading by hit angle and distance."""
        H, k, f, idx, cols = self.height, TEXELS_PER_M, self.focal_px, self._idx, self._cols
        cc = rel[0] * rel[0] + rel[1] * rel[1] - R * R             # (N,) > 0: camera outside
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
        if not vis.any():
            return
        vcols = np.flatnonzero(vis)
        c0, c1 = int(vcols[0]), int(vcols[-1]) + 1
        sl = slice(c0, c1)
        vis_c = vis[sl]
        t_hc = np.where(vis_c, t_h[sl], self.max_depth_m)
        who_c = who[sl]
        cos_in = sq[cols[sl], who_c] * (self._inv_norm[sl] / R)
        hh = self.human_height_m
        # head and hair only within the head radius around the body axis
        limit = np.where(cos_in * cos_in > 1.0 - _HEAD_RADIUS_FRAC ** 2,
                         round(hh * k), round(_HUMAN_BANDS[2] * hh * k))
        limit = np.where(vis_c, limit, 0).astype(np.uint32)
        # palette row of (human, shading bin by hit angle and distance)
        gain = (0.45 + 0.55 * cos_in) / (1.0 + 0.04 * t_hc)
        g_bin = np.minimum((gain * _HUMAN_SHADE_BINS).astype(np.int64), _HUMAN_SHADE_BINS - 1)
        col_pal = (self._human_pal_base + (who_c * _HUMAN_SHADE_BINS + g_bin) * 5).astype(np.int32)
        # pixel rows covered: the body's vertical span at the nearest hit
        t_near = float(t_h[vcols].min())
        r0 = max(math.ceil(self._h2 - f * (hh - self.camera_height_m) / t_near) - 1, 0)
        r1 = min(math.ceil(self._h2 + f * self.camera_height_m / t_near) + 1, H)
        t32 = t_hc.astype(np.float32)
        hv = self._row_coef_k[r0:r1] * t32
        hv += np.float32(self.camera_height_m * k)
        hi = hv.astype(np.int32)                                    # height texel
        hmask = hi.view(np.uint32) < limit
        hi &= WALL_V - 1
        h_idx = self._band_lut.take(hi)
        h_idx += col_pal
        np.copyto(idx[r0:r1, sl], h_idx, where=hmask)
        np.copyto(depth[r0:r1, sl], t32, where=hmask)

    def _to_rgb(self):
        """(H, W, 3) uint8 image of the palette indices: one uint32 gather, RGBA -> RGB."""
        self._palette_u32.take(self._idx, out=self._rgba)
        rgba = self._rgba.view(np.uint8).reshape(self.height, self.width, 4)
        if self._cv2 is not None:
            return self._cv2.cvtColor(rgba, self._cv2.COLOR_RGBA2RGB)
        return np.ascontiguousarray(rgba[..., :3])  # pragma: no cover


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
# Depth scan (no image)
# ----------------------------------------------------------------------------------------------

def ray_offsets(n_rays: int, hfov_deg: float) -> np.ndarray:
    """(n_rays,) camera-frame lateral offsets xc of evenly spaced column-centre rays over the field of
    view, leftmost first, as `EgoRenderer` lays its columns: ray = (forward 1, left -xc)."""
    f = (n_rays / 2.0) / math.tan(math.radians(float(hfov_deg)) / 2.0)
    return (np.arange(n_rays) + 0.5 - n_rays / 2.0) / f


def depth_scan(walls, robot_pose, humans_xy, xc: np.ndarray, max_depth_m: float,
               human_radius_m: float = 0.3) -> np.ndarray:
    """(R,) float32 depth [m] along the optical axis of one horizontal row of rays at camera height,
    nearest of walls (vertical segments) and human cylinders, max_depth_m where nothing is nearer.

    walls are floor-to-ceiling and pedestrians taller than the camera, so in this 2.5D world this
    row is what every row of the depth image between floor and ceiling would see; `xc` from
    `ray_offsets`. No colour is computed: walls wholly behind the camera or wholly outside the
    rays' wedge are dropped, then one (R, S) wall and one (R, N) cylinder intersection
    (`depth_scan_batch` for one robot)."""
    return depth_scan_batch([walls], [robot_pose], [humans_xy], xc, max_depth_m, human_radius_m)[0]


def depth_scan_batch(walls_list, poses, humans_list, xc: np.ndarray, max_depth_m: float,
                     human_radius_m: float = 0.3) -> np.ndarray:
    """(n, R) float32: row i is `depth_scan(walls_list[i], poses[i], humans_list[i], ...)`, bit for bit.

    One set of numpy calls for n robots in n scenes (the training envs stepped in lockstep): every robot's
    walls and pedestrians are concatenated into one list. A wall is intersected only with the rays of its
    angular span (plus one ray of margin each side: the intersection decides): for a wall wholly in front of
    the camera, the rays between its end points'; for one reaching behind it, the rays from its front end
    point's to the side where it crosses the camera's lateral axis (every ray if it passes through the
    camera); none for a wall wholly behind it. Each (wall, ray) and (pedestrian, ray) pair goes through the same
    floating-point operations whatever the other robots are, and the nearest hit is kept per robot and ray.
    The walls' end point coordinates are kept as separate arrays (numpy is slow on a length-2 innermost
    axis). `xc` ascending, as `ray_offsets` gives it."""
    n, r_n = len(poses), len(xc)
    cs = np.array([(math.cos(float(p[2])), math.sin(float(p[2]))) for p in poses], np.float64).reshape(n, 2)
    org = np.array([(float(p[0]), float(p[1])) for p in poses], np.float64).reshape(n, 2)
    c, s = cs[:, :1], cs[:, 1:]
    dx = (c + s * xc).reshape(-1)                             # (n * R,) as depth_scan's, per robot
    dy = (s - c * xc).reshape(-1)
    best = np.full(n * r_n, float(max_depth_m))
    walls = [np.asarray(w, np.float64).reshape(-1, 4) for w in walls_list]      # rows (ax, ay, bx, by)
    owner = np.repeat(np.arange(n), [len(w) for w in walls])
    if len(owner):
        rel = np.concatenate(walls) - np.concatenate([org, org], axis=1)[owner]   # (S, 4) in the robot's frame
        co, so = c[owner, 0], s[owner, 0]                     # (S,)
        seen = np.flatnonzero((rel[:, 0] * co + rel[:, 1] * so > 0) | (rel[:, 2] * co + rel[:, 3] * so > 0))
        ax, ay, bx, by = rel.T[:, seen]                       # walls wholly behind the camera meet no ray
        owner, co, so = owner[seen], co[seen], so[seen]
        fwd0, fwd1 = ax * co + ay * so, bx * co + by * so
        left0, left1 = ay * co - ax * so, by * co - bx * so
        a0 = fwd0 > 0                                         # end point 0 is the (or a) front one
        front = a0 & (fwd1 > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            q0, q1 = left0 / fwd0, left1 / fwd1               # -xc of the ray through each end point
            # a wall reaching behind the camera: the part in front runs from its front end point's ray to
            # the side where it crosses the camera's lateral axis (left_x there)
            ff, fb = np.where(a0, fwd0, fwd1), np.where(a0, fwd1, fwd0)
            lf, lb = np.where(a0, left0, left1), np.where(a0, left1, left0)
            left_x = lf + ff / (ff - fb) * (lb - lf)
        qf = np.where(a0, q0, q1)
        q_hi = np.where(front, np.maximum(q0, q1), np.where(left_x < -1e-9, qf, np.inf))
        q_lo = np.where(front, np.minimum(q0, q1), np.where(left_x > 1e-9, qf, -np.inf))
        lo = np.maximum(np.searchsorted(xc, -q_hi) - 1, 0)
        hi = np.minimum(np.searchsorted(xc, -q_lo, side="right") + 1, r_n)
        span = (hi - lo).clip(0)
        wall = np.repeat(np.arange(len(owner)), span)         # one entry per (wall, ray) pair
        if len(wall):
            first = np.cumsum(span) - span - lo
            idx = np.arange(len(wall)) - first[wall] + owner[wall] * r_n   # (robot, ray) of each pair
            ex, ey = (bx - ax)[wall], (by - ay)[wall]
            wx, wy = ax[wall], ay[wall]
            dxo, dyo = dx[idx], dy[idx]
            den = dxo * ey - dyo * ex
            with np.errstate(divide="ignore", invalid="ignore"):
                inv = 1.0 / den
                t = (wx * ey - wy * ex) * inv
                u = (dyo * wx - dxo * wy) * inv
            hit = (t > 1e-6) & (u >= 0.0) & (u <= 1.0)
            np.minimum.at(best, idx[hit], t[hit])
    hums = [np.asarray(h, np.float64).reshape(-1, 2) for h in humans_list]
    owner = np.repeat(np.arange(n), [len(h) for h in hums])
    if len(owner):
        rel = np.concatenate(hums) - org[owner]
        # a pedestrian wholly behind the camera (centre more than a radius behind its lateral axis) meets no ray
        seen = np.flatnonzero(rel[:, 0] * c[owner, 0] + rel[:, 1] * s[owner, 0] > -human_radius_m - 1e-3)
        rel, owner = rel[seen], owner[seen]
    if len(owner):
        rx, ry = rel[:, 0:1], rel[:, 1:2]                     # (N, 1)
        n2 = 1.0 + xc * xc                                    # (R,)
        rows = owner[:, None] * r_n + np.arange(r_n)          # (N, R) (robot, ray) of each pair
        b = dx[rows] * rx + dy[rows] * ry
        cc = rx * rx + ry * ry - human_radius_m * human_radius_m
        disc = b * b - n2 * cc
        th = (b - np.sqrt(np.maximum(disc, 0.0))) / n2
        hit = (disc > 0) & (th > 1e-6) & (cc > 0)
        np.minimum.at(best, rows[hit], th[hit])
    return best.reshape(n, r_n).astype(np.float32)
