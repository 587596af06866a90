"""Typed, frozen configuration of the simulator (the `sim` section) and of the data collection that
drives it under the keep-out gate (stage 01, the `collect` section). No file reading here:
`socialwm/config.py` builds these from params.yaml and validates each field against the bounds in
its `metadata` ("min", "max", "choices")."""
from __future__ import annotations

from dataclasses import dataclass, field


def _f(default, lo=None, hi=None, choices=None, **kw):
    meta = {}
    if lo is not None:
        meta["min"] = lo
    if hi is not None:
        meta["max"] = hi
    if choices is not None:
        meta["choices"] = tuple(choices)
    return field(default=default, metadata=meta, **kw)


@dataclass(frozen=True)
class CameraConfig:
    """Forward pinhole camera on the robot."""
    width: int = _f(128, 16, 1024)
    height: int = _f(128, 16, 1024)
    hfov_deg: float = _f(90.0, 30.0, 150.0)
    camera_height_m: float = _f(1.0, 0.2, 2.0)
    wall_height_m: float = _f(2.5, 1.0, 5.0)
    human_height_m: float = _f(1.75, 0.5, 2.5)
    max_depth_m: float = _f(20.0, 1.0, 100.0)


@dataclass(frozen=True)
class RobotConfig:
    """Disc robot; the action is a body-frame displacement (fwd, lat, yaw) per step."""
    radius_m: float = _f(0.25, 0.05, 1.0)
    fwd_min_m: float = _f(-0.1, -1.0, 0.0)
    fwd_max_m: float = _f(0.25, 0.01, 1.0)
    lat_max_m: float = _f(0.1, 0.0, 1.0)
    yaw_max_rad: float = _f(0.35, 0.01, 3.14)
    step_s: float = _f(0.25, 0.01, 2.0)
    physics_substeps: int = _f(4, 1, 64)

    @property
    def action_low(self) -> tuple[float, float, float]:
        """Lower command bounds (fwd, lat [m], yaw [rad]): what the env clips to, the models normalise by."""
        return (self.fwd_min_m, -self.lat_max_m, -self.yaw_max_rad)

    @property
    def action_high(self) -> tuple[float, float, float]:
        """Upper command bounds (fwd, lat [m], yaw [rad])."""
        return (self.fwd_max_m, self.lat_max_m, self.yaw_max_rad)


@dataclass(frozen=True)
class HumanConfig:
    """Pedestrians: ORCA discs walking waypoint routes.

    robot_awareness in [0, 1]: how strongly humans avoid the robot (humans' ORCA sees the robot
    as a disc of awareness * (robot radius + 0.2 m); 0 = humans ignore the robot).
    robot_clearance_m: a human's move is cut short so that its centre never comes closer than this
    to the robot's (0 = off): ORCA leaves half of each avoidance to the other agent, which a robot
    that stands still never takes, so without it pedestrians walk into a standing robot. With the
    default (robot radius + human radius + 2 cm) every contact is one the robot's own move makes.
    oncoming_prob / crossing_prob: fraction of humans spawned ahead on the robot's route walking
    back toward its start / crossing its route; the rest wander between random anchors.
    max_count applies to the home family, transfer_max_count to the transfer family."""
    radius_m: float = _f(0.3, 0.1, 0.6)
    speed_m_per_step: float = _f(0.25, 0.0, 1.0)
    speed_jitter: float = _f(0.2, 0.0, 0.9)
    min_count: int = _f(0, 0, 32)
    max_count: int = _f(6, 0, 32)
    transfer_max_count: int = _f(8, 0, 32)
    robot_awareness: float = _f(0.7, 0.0, 1.0)
    robot_clearance_m: float = _f(0.57, 0.0, 2.0)
    oncoming_prob: float = _f(0.5, 0.0, 1.0)
    crossing_prob: float = _f(0.4, 0.0, 1.0)
    orca_time_horizon_s: float = _f(1.0, 0.1, 10.0)
    orca_neighbor_dist_m: float = _f(4.0, 0.5, 20.0)
    stuck_steps: int = _f(12, 2, 200)


@dataclass(frozen=True)
class EpisodeConfig:
    """Episode sampling, termination and reward.
    reward = (geodesic distance decrease, m) - collision_penalty * collision."""
    geodesic_min_m: float = _f(3.0, 0.5, 50.0)
    geodesic_max_m: float = _f(12.0, 1.0, 100.0)
    max_steps: int = _f(500, 1, 100000)
    success_radius_m: float = _f(0.2, 0.01, 2.0)
    collision_dist_m: float = _f(0.55, 0.1, 2.0)
    personal_space_m: float = _f(1.0, 0.1, 5.0)
    collision_penalty: float = _f(1.0, 0.0, 100.0)


@dataclass(frozen=True)
class GateConfig:
    """Keep-out gate (collect mode only)."""
    distance_m: float = _f(0.7, 0.0, 3.0)


@dataclass(frozen=True)
class SimConfig:
    """The simulator. appearance: how home scenes look ('uniform': one wall colour per corridor
    side, one floor; 'distinct': per-room walls and floors, furniture kinds, door frames, windows,
    pictures; docs/simulator.md); transfer scenes keep their own look."""
    family: str = _f("home", choices=("home", "transfer"))
    split: str = _f("train", choices=("train", "val", "test"))
    n_scenes: int = _f(200, 1, 100000)
    grid_res_m: float = _f(0.1, choices=(0.05, 0.1))
    appearance: str = _f("uniform", choices=("uniform", "distinct"))
    camera: CameraConfig = field(default_factory=CameraConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    humans: HumanConfig = field(default_factory=HumanConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    gate: GateConfig = field(default_factory=GateConfig)


@dataclass(frozen=True)
class CollectConfig:
    """Stage 01 (socialwm.collect): episodes and scenes per split, shards, the behaviour policy's chunk
    intents (p_*, normalised), chunk lengths and action noise; calibration_episodes: eval-mode episodes
    for the A* / stand-still collision rates."""

    train_episodes: int = field(default=1500, metadata={"min": 1})
    val_episodes: int = field(default=200, metadata={"min": 1})
    train_scenes: int = field(default=40, metadata={"min": 1})
    val_scenes: int = field(default=10, metadata={"min": 1})
    max_steps: int = field(default=45, metadata={"min": 2, "max": 500})
    episodes_per_shard: int = field(default=50, metadata={"min": 1})
    workers: int = field(default=0, metadata={"min": 0})  # 0 = one per CPU core
    jpeg_quality: int = field(default=95, metadata={"min": 50, "max": 100})
    seed: int = field(default=0, metadata={"min": 0})
    # behaviour policy: chunk intent probabilities (normalised), chunk length range, noise
    p_proceed: float = field(default=0.45, metadata={"min": 0.0, "max": 1.0})
    p_turn: float = field(default=0.1, metadata={"min": 0.0, "max": 1.0})
    p_wait: float = field(default=0.2, metadata={"min": 0.0, "max": 1.0})
    p_bypass: float = field(default=0.2, metadata={"min": 0.0, "max": 1.0})
    p_toward_human: float = field(default=0.05, metadata={"min": 0.0, "max": 1.0})
    chunk_min_steps: int = field(default=3, metadata={"min": 1})
    chunk_max_steps: int = field(default=10, metadata={"min": 1})
    action_noise: float = field(default=0.15, metadata={"min": 0.0, "max": 1.0})  # fraction of each bound
    calibration_episodes: int = field(default=100, metadata={"min": 0})

    def __post_init__(self):
        if self.chunk_max_steps < self.chunk_min_steps:
            raise ValueError("chunk_max_steps must be >= chunk_min_steps")
        if sum(self.chunk_probs) <= 0:
            raise ValueError("at least one chunk probability (p_*) must be positive")

    @property
    def chunk_probs(self) -> tuple[float, ...]:
        return (self.p_proceed, self.p_turn, self.p_wait, self.p_bypass, self.p_toward_human)


def max_humans(cfg: SimConfig) -> int:
    """Maximum human count of the configured family."""
    return cfg.humans.transfer_max_count if cfg.family == "transfer" else cfg.humans.max_count
