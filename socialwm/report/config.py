"""Typed config of the report stage (08): how many figures / videos, their size and frame rate.

Bounds live in ``field(metadata=...)`` and are validated by the params loader and ``__post_init__``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.schema import check_bounds


@dataclass(frozen=True)
class ReportConfig:
    """reports/<profile>/README.md and its figures.

    videos: top-down GIFs of closed-loop episodes (0 = none); video_fps: their frame rate;
    video_max_frames: longer episodes are subsampled to this many frames; video_size_px: the GIF's
    width and height. figure_dpi: resolution of the README's PNG figures.
    qualitative_examples: held-out blocked windows in the nominal-vs-realizable figure (paper Fig.
    "qualitative"); neighbour_pool_frames: validation frames searched for the nearest neighbours
    of the imagined latents (0 = every validation frame).
    """

    videos: int = field(default=3, metadata={"min": 0, "max": 10})
    video_fps: int = field(default=8, metadata={"min": 1, "max": 30})
    video_max_frames: int = field(default=120, metadata={"min": 10, "max": 1000})
    video_size_px: int = field(default=240, metadata={"min": 120, "max": 800})
    figure_dpi: int = field(default=90, metadata={"min": 40, "max": 300})
    qualitative_examples: int = field(default=2, metadata={"min": 0, "max": 6})
    neighbour_pool_frames: int = field(default=0, metadata={"min": 0})

    def __post_init__(self):
        check_bounds(self)
