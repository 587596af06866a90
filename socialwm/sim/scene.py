"""Scenes: one procedural floorplan, identified as "<family>-<split>-<index:04d>"."""
from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass, field

import numpy as np

from socialwm.sim import floorplan

FAMILIES = ("home", "transfer")
SPLITS = ("train", "val", "test")
APPEARANCES = ("uniform", "distinct")


@dataclass
class Scene:
    """walls (S,2,2) float64 m; wall_texture (S,) int; wall_rgb (S,3) uint8;
    polygons: list of (4,2) CCW boxes the walls are the edges of (ORCA obstacles);
    bounds (xmin, ymin, xmax, ymax) m; seed the generator seed; appearance 'uniform' | 'distinct'
    (sim.appearance; distinct homes carry their floorplan layout, rooms and door gaps, for
    `scene_appearance`)."""
    scene_id: str
    family: str
    split: str
    index: int
    walls: np.ndarray
    wall_texture: np.ndarray
    wall_rgb: np.ndarray
    polygons: list
    bounds: tuple
    seed: int
    grids: dict = field(default_factory=dict, repr=False)   # (radius_m, res_m) -> NavGrid cache
    appearance: str = "uniform"
    layout: dict | None = field(default=None, repr=False)


def scene_seed(family: str, split: str, index: int) -> int:
    """Stable seed from (family, split, index): different splits never share a seed stream."""
    return int(np.random.SeedSequence(
        [zlib.crc32(family.encode()), zlib.crc32(split.encode()), int(index)]).generate_state(1)[0])


@functools.lru_cache(maxsize=512)
def make_scene(family: str, split: str, index: int, appearance: str = "uniform") -> Scene:
    """Deterministic scene; cached, so grids built on it are shared by all episodes. The geometry
    does not depend on `appearance`; 'distinct' changes only how a home looks (transfer scenes keep
    their look)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; use one of {FAMILIES}")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; use one of {SPLITS}")
    if appearance not in APPEARANCES:
        raise ValueError(f"unknown appearance {appearance!r}; use one of {APPEARANCES}")
    seed = scene_seed(family, split, index)
    rng = np.random.default_rng(seed)
    layout = None
    if family == "home":
        if appearance == "distinct":
            layout = {"gaps": []}
        boxes, bounds = floorplan.home_floorplan(rng, layout)
    else:
        appearance = "uniform"
        boxes, bounds = floorplan.transfer_floorplan(rng)
    walls, tex, rgb, polys = floorplan.boxes_to_segments(boxes)
    t = floorplan.WALL_THICKNESS_M
    bounds = (bounds[0] - t, bounds[1] - t, bounds[2] + t, bounds[3] + t)
    walls.setflags(write=False)
    return Scene(f"{family}-{split}-{index:04d}", family, split, int(index), walls, tex, rgb,
                 polys, bounds, seed, appearance=appearance, layout=layout)


@functools.lru_cache(maxsize=48)
def _appearance_of(family: str, split: str, index: int):
    from socialwm.sim.textures import HomeAppearance

    sc = make_scene(family, split, index, "distinct")
    return HomeAppearance(sc.walls, sc.wall_texture, sc.wall_rgb, sc.layout, sc.bounds, sc.seed)


def scene_appearance(scene: Scene):
    """The renderer's per-scene look (`textures.HomeAppearance`, pass it as EgoRenderer.render's
    `appearance`) of a distinct home; None for uniform scenes. Built from the scene seed (the
    same in every process) and cached for the last 48 scenes (5-8 MB each, mostly its wall atlas), so that
    collection cycling through a split's scenes builds each once."""
    if scene.appearance != "distinct":
        return None
    return _appearance_of(scene.family, scene.split, scene.index)


def scene_from_id(scene_id: str) -> Scene:
    """"home-train-0007" -> the Scene (cached)."""
    family, split, index = scene_id.rsplit("-", 2)
    return make_scene(family, split, int(index))


def scene_of_spec(spec: dict) -> Scene:
    """The Scene of an episode spec (`SocialNavEnv.episode_spec()`): by its scene_id, else family, split, index."""
    if "scene_id" in spec:
        return scene_from_id(spec["scene_id"])
    return make_scene(spec["family"], spec["split"], int(spec["scene_index"]))
