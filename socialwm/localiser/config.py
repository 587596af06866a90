"""Typed configs of the goal localiser (`localiser`: the depth CNN and the map matching) and of its training
in stage 04 (`train_localiser`). Imports no torch."""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.schema import check_bounds
from socialwm.training_config import TrainingConfig


@dataclass(frozen=True)
class LocaliserConfig:
    """channels: the CNN's conv widths, each halving the image height (the columns stay: one column per ray);
    rays: depth columns predicted per image (the depth camera's row, over the camera's field of view);
    input_height: the image is resized to input_height x rays before the CNN; max_depth_m: the depth
    range (the depth camera's, 0-10 m).

    Matching (`socialwm.localiser.matcher`): a pose's score is the mean over the rays that hit something of
    min(d, match_clip_m)^2, d the distance of the ray's end point to the nearest wall on a match_res_m raster
    of the map; yaw_bins headings per free map cell; each node is searched within search_radius (x the
    memory's node spacing) of the node before it, with prior_weight x the squared distance [m^2] from the
    point one spacing ahead of that node along its heading added (node images face along the route); the
    best pose is refined on a 5 x 5 x 5 grid of refine_m / refine_deg steps; beam: the chains of node poses kept
    (each extended by its node's `beam` best distinct poses; 1 = greedy, node by node).

    Search (the policy): the robot heads for the best of up to `hypotheses` distinct goal places (the last
    nodes of the best chains; with the final image alone, its best distinct places on the map) and, when it
    comes within arrive_m of one and the episode goes on, for the next."""

    ARCHITECTURE = ("channels", "rays", "input_height", "max_depth_m")   # what a checkpoint fixes

    channels: tuple[int, ...] = (8, 16, 24, 32, 32)
    rays: int = field(default=64, metadata={"min": 4, "max": 1024})
    input_height: int = field(default=128, metadata={"min": 32, "max": 1024})
    max_depth_m: float = field(default=10.0, metadata={"min": 0.5, "max": 100.0})
    match_res_m: float = field(default=0.05, metadata={"min": 0.005, "max": 1.0})
    match_clip_m: float = field(default=0.25, metadata={"min": 0.01, "max": 5.0})
    yaw_bins: int = field(default=72, metadata={"min": 4, "max": 3600})
    search_radius: float = field(default=1.3, metadata={"min": 0.1, "max": 100.0})
    prior_weight: float = field(default=0.01, metadata={"min": 0.0, "max": 100.0})
    refine_m: float = field(default=0.025, metadata={"min": 0.0, "max": 1.0})
    refine_deg: float = field(default=1.5, metadata={"min": 0.0, "max": 30.0})
    beam: int = field(default=4, metadata={"min": 1, "max": 64})
    hypotheses: int = field(default=3, metadata={"min": 1, "max": 64})
    arrive_m: float = field(default=0.15, metadata={"min": 0.01, "max": 5.0})

    def __post_init__(self):
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))  # YAML lists, Python lists
        check_bounds(self)
        if not self.channels or any(int(c) < 1 for c in self.channels):
            raise ValueError(f"LocaliserConfig.channels must be positive widths, got {self.channels!r}")
        if self.input_height % (2 ** len(self.channels)):
            raise ValueError(f"LocaliserConfig.input_height={self.input_height} must be divisible by "
                             f"2^{len(self.channels)} (each conv halves the height)")


@dataclass(frozen=True)
class TrainLocaliserConfig(TrainingConfig):
    """Stage 04's training of the depth CNN (the shared fields: `socialwm.training_config.TrainingConfig`):
    L1 on the log depth of every ray against the depth camera's row at the frame's pose (walls and the
    frame's pedestrians). calibration_views: views of the val scenes rendered without pedestrians at
    collected poses (as goal images are): the predicted depth is scaled by the median ratio of true to
    predicted depth on them (0 = no scaling). eval_episodes: val-scene episodes whose route nodes are
    localised for the report (0 = none). max_train_frames: every k-th frame of a split, at most this many
    (0 = all; the frames are held in RAM at input_height x rays x 3 bytes each). eval_spacing_m: the node spacing
    of those routes (keep it at eval.subgoal_spacing_m)."""

    epochs: int = field(default=8, metadata={"min": 1, "max": 10000})
    batch_size: int = field(default=128, metadata={"min": 1, "max": 65536})
    lr: float = field(default=2e-3, metadata={"min": 1e-7, "max": 1.0})
    weight_decay: float = field(default=0.01, metadata={"min": 0.0, "max": 10.0})
    windows_per_epoch: int = field(default=32000, metadata={"min": 0})
    val_windows: int = field(default=2000, metadata={"min": 0})
    calibration_views: int = field(default=400, metadata={"min": 0, "max": 100000})
    eval_episodes: int = field(default=10, metadata={"min": 0, "max": 10000})
    max_train_frames: int = field(default=80000, metadata={"min": 0})
    eval_spacing_m: float = field(default=1.0, metadata={"min": 0.05, "max": 100.0})
