"""sim.appearance: 'uniform' renders the home look exactly as before, 'distinct' gives every room
its own walls and floor, deterministically from the scene seed, and leaves geometry alone."""
import dataclasses
import hashlib

import numpy as np
import pytest

from socialwm.sim.config import CameraConfig, SimConfig
from socialwm.sim.env import SocialNavEnv
from socialwm.sim.render import EgoRenderer
from socialwm.sim.scene import make_scene, scene_appearance
from socialwm.sim.textures import HomeAppearance

# sha256 of 8 frames (scenes home-train-0000 / 0003, 4 poses each) of the uniform home look,
# recorded with the renderer before the distinct appearance existed
UNIFORM_SHA = {48: "c407e178f2727c9c86c1ef19dc49b9c247ba560ec8f0db04e99d368d3ac0be6a",
               128: "c88f68865300e8e519c6ba6d8e6a76adccbaa2ffbd59150674a7c2a43eac1dc5"}
NO_H, NO_RGB = np.zeros((0, 2)), np.zeros((0, 3), np.uint8)


def _frames(ren, appearance, indices=(0, 3)):
    out = []
    for idx in indices:
        sc = make_scene("home", "train", idx, appearance)
        b = sc.bounds
        for k in range(4):
            pose = (b[0] + (b[2] - b[0]) * (0.2 + 0.2 * k), b[1] + (b[3] - b[1]) * 0.5, 0.9 * k)
            rgb, _ = ren.render(sc.walls, sc.wall_texture, sc.wall_rgb, pose, NO_H, NO_RGB, "home",
                                appearance=scene_appearance(sc))
            out.append(rgb)
    return out


@pytest.mark.parametrize("size", [48, 128])
def test_uniform_is_the_old_look(size):
    ren = EgoRenderer(CameraConfig(width=size, height=size))
    h = hashlib.sha256()
    for rgb in _frames(ren, "uniform"):
        h.update(rgb.tobytes())
    assert h.hexdigest() == UNIFORM_SHA[size]


def test_uniform_after_distinct_in_one_renderer_is_unchanged():
    ren = EgoRenderer(CameraConfig(width=48, height=48))
    _frames(ren, "distinct")
    h = hashlib.sha256()
    for rgb in _frames(ren, "uniform"):
        h.update(rgb.tobytes())
    assert h.hexdigest() == UNIFORM_SHA[48]


def test_distinct_keeps_geometry_and_changes_the_look():
    u, d = make_scene("home", "train", 2), make_scene("home", "train", 2, "distinct")
    np.testing.assert_array_equal(u.walls, d.walls)
    assert u.bounds == d.bounds
    ren = EgoRenderer(CameraConfig(width=48, height=48))
    fu, fd = _frames(ren, "uniform", (2,)), _frames(ren, "distinct", (2,))
    assert all(np.abs(a.astype(int) - b.astype(int)).mean() > 5 for a, b in zip(fu, fd))
    assert make_scene("transfer", "train", 0, "distinct").appearance == "uniform"


def test_distinct_walls_are_the_same_lines_and_depth():
    sc = make_scene("home", "train", 4, "distinct")
    a = scene_appearance(sc)
    assert len(a.walls) > len(sc.walls)                         # faces split at room edges
    length = lambda w: np.hypot(*(w[:, 1] - w[:, 0]).T).sum()  # noqa: E731
    assert length(a.walls) == pytest.approx(length(sc.walls))
    ren = EgoRenderer(CameraConfig(width=64, height=48))
    b = sc.bounds
    for k in range(6):
        pose = (b[0] + (b[2] - b[0]) * (0.1 + 0.15 * k), b[1] + (b[3] - b[1]) * (0.3 + 0.08 * k), 1.1 * k)
        _, d_u = ren.render(sc.walls, sc.wall_texture, sc.wall_rgb, pose, NO_H, NO_RGB, "home")
        _, d_d = ren.render(sc.walls, sc.wall_texture, sc.wall_rgb, pose, NO_H, NO_RGB, "home", appearance=a)
        np.testing.assert_allclose(d_d, d_u, atol=1e-4)


def test_distinct_is_deterministic_from_the_seed():
    sc = make_scene("home", "val", 1, "distinct")
    a = scene_appearance(sc)
    b = HomeAppearance(sc.walls, sc.wall_texture, sc.wall_rgb, sc.layout, sc.bounds, sc.seed)
    np.testing.assert_array_equal(a.atlas, b.atlas)
    np.testing.assert_array_equal(a.wall_rgb, b.wall_rgb)
    np.testing.assert_array_equal(a.floor_grid, b.floor_grid)
    np.testing.assert_array_equal(a.decal_rgb, b.decal_rgb)


def test_rooms_differ_in_walls_and_floor():
    sc = make_scene("home", "train", 0, "distinct")
    a = scene_appearance(sc)
    rooms = sc.layout["rooms"]
    assert len(rooms) >= 3
    mats, ren = [], EgoRenderer(CameraConfig(width=64, height=64))
    floors = []
    for r in rooms:
        cx, cy = (r[0] + r[2]) / 2, (r[1] + r[3]) / 2
        ix = int((cx - a.grid_origin[0]) / 0.05)
        iy = int((cy - a.grid_origin[1]) / 0.05)
        mats.append(int(a.floor_grid[iy, ix]))
        rgb, depth = ren.render(sc.walls, sc.wall_texture, sc.wall_rgb, (cx, cy, 0.0), NO_H, NO_RGB,
                                "home", appearance=a)
        floors.append(rgb[-4:].reshape(-1, 3).mean(0))       # the floor just in front
    assert len(set(mats)) == len(mats)                          # one material per room
    floors = np.array(floors)
    gaps = np.abs(floors[:, None] - floors[None]).sum(-1)[np.triu_indices(len(floors), 1)]
    assert gaps.min() > 3.0
    looks = np.unique(np.c_[a.wall_texture, a.wall_rgb], axis=0)
    assert len(looks) >= len(rooms) + 2                        # a look per room, furniture kinds
    assert (a.atlas >= 32).any()                               # decals: frames, windows, pictures


def test_env_uses_the_param():
    cfg = dataclasses.replace(SimConfig(), appearance="distinct",
                              camera=dataclasses.replace(SimConfig().camera, width=48, height=48))
    env = SocialNavEnv(cfg)
    obs, _ = env.reset(seed=0, options={"scene_index": 0})
    env_u = SocialNavEnv(dataclasses.replace(cfg, appearance="uniform"))
    obs_u, _ = env_u.reset(seed=0, options={"scene_index": 0})
    np.testing.assert_array_equal(obs["pose"], obs_u["pose"])
    assert (obs["rgb"] != obs_u["rgb"]).any()
