"""Typed configs of the planner (paper section 3.6): propose-imagine-evaluate-select with the CVAE's
candidates (`PlannerConfig`, the `planner` section) and the cross-entropy method, the MPC proposer of
the planners ablation (`CEMConfig`, `ablations.cem`).

Bounds live in ``field(metadata=...)`` and are validated by the params loader and ``__post_init__``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from socialwm.eval.goals import IMAGE_GOALS, POSITION_GOALS
from socialwm.schema import check_bounds

TAU_RULES = ("youden", "free_quantile", "blocked_recall")
FALLBACK_LABELS = {"wait": "wait", "min_residual": "least residual"}   # planner.fallback as tables print it
POSITION_DISTANCES = ("euclidean", "geodesic")
IMAGE_COSTS = ("cosine_max", "cosine_last", "cosine_token_max", "mse_last")   # socialwm.planner.select.image_cost


@dataclass(frozen=True)
class PlannerConfig:
    """Propose-imagine-evaluate-select.

    candidates: K action chunks proposed per step (H = the world model's horizon_len);
    tau: admissibility threshold on c_safe (mean ID residual over the chunk, normalised action
    units), null = calibrated on validation chunks by `tau_rule`: 'youden' maximises TPR - FPR of
    c_safe for "the recorded chunk holds a blocked step" against "it does not"; 'free_quantile'
    takes the `tau_free_quantile` quantile of c_safe over fully free chunks (that share of
    realizable chunks stays admissible); 'blocked_recall' takes the highest threshold that rejects at
    least `tau_blocked_recall` of the blocked chunks (missing a block costs more than a needless
    rejection). calibration_chunks: validation chunks scored (0 = all).
    safety_metric: the per-transition residual inside c_safe: 'xy' (the paper's ||a - I(.)||_xy) or
    'xy_whitened' (each axis divided by the ID head's predicted standard deviation).
    fallback when no candidate is admissible: 'wait' (no translation, no turn: the robot yields)
    or 'min_residual' (execute the candidate with the smallest c_safe).
    proposal_temperature: the CVAE prior is sampled as N(0, temperature^2 I): above 1 widens the
    candidates beyond the behaviour data's most likely continuation (the paper does not say; 1 =
    plain prior); proposal_include_mean: candidate 0 is the prior's mode (the likeliest chunk).
    jpeg_roundtrip: JPEG-compress each observation at the collection's quality before encoding,
    so that the encoder sees what it saw when the cache was built.
    position_distance: the distance inside the position goals' cost (eq. 9): 'euclidean' (the
    paper's ||x - p_g||) or 'geodesic' (shortest-path distance on the scene's occupancy map, the
    map A* and ORCA plan on; it knows walls, not humans).
    image_cost: the image goals' cost of a chunk's imagined latents (`socialwm.planner.select.image_cost`):
    'cosine_max' (the paper's eq. 10: minus the best cosine over the chunk's steps), 'cosine_last',
    'cosine_token_max' (mean per-token cosine) or 'mse_last' (DINO-WM / LeWM).
    rollout_runtime: what runs the world model's rollout of the candidates on the CPU: 'torch' (eager) or
    'openvino' (compiled from the same weights, fp32; `socialwm.planner.rollout_runtime`); CUDA runs torch.

    A field whose metadata names `goals` only affects those goal settings: it is left out of the
    identity of the other settings' evaluation runs (`socialwm.eval.runner.run_hash`).
    """

    candidates: int = field(default=8, metadata={"min": 1, "max": 4096})
    tau: Optional[float] = field(default=None, metadata={"min": 0.0})
    tau_rule: str = field(default="youden", metadata={"choices": list(TAU_RULES)})
    tau_free_quantile: float = field(default=0.9, metadata={"min": 0.5, "max": 1.0})
    tau_blocked_recall: float = field(default=0.9, metadata={"min": 0.5, "max": 1.0})
    calibration_chunks: int = field(default=4000, metadata={"min": 0})
    safety_metric: str = field(default="xy", metadata={"choices": ["xy", "xy_whitened"]})
    fallback: str = field(default="wait", metadata={"choices": ["wait", "min_residual"]})
    proposal_temperature: float = field(default=1.0, metadata={"min": 0.0, "max": 10.0})
    proposal_include_mean: bool = True
    jpeg_roundtrip: bool = True
    position_distance: str = field(default="euclidean", metadata={"choices": list(POSITION_DISTANCES),
                                                                  "goals": POSITION_GOALS})
    image_cost: str = field(default="cosine_max", metadata={"choices": list(IMAGE_COSTS), "goals": IMAGE_GOALS})
    num_threads: int = field(default=1, metadata={"min": 0, "max": 256})
    device: str = field(default="cpu", metadata={"choices": ["auto", "cpu", "cuda"]})
    rollout_runtime: str = field(default="torch", metadata={"choices": ["torch", "openvino"]})

    def proposals(self) -> str:
        """The CVAE candidates in words, for the reports: 'K=8 CVAE chunks (prior temperature 2, ...)'."""
        return (f"K={self.candidates} CVAE chunks (prior temperature {self.proposal_temperature:g}"
                + (", the paper samples the plain prior)" if self.proposal_temperature != 1 else ")"))

    def __post_init__(self):
        check_bounds(self)


@dataclass(frozen=True)
class CEMConfig:
    """Cross-entropy method (LeWM's planner; its paper scale: 300 samples, 30 iterations, 30 elites).

    samples: chunks drawn per iteration; iterations: refits per planning step; elites: cheapest
    samples the Gaussian is refitted to; init_std / min_std: initial and floor standard deviation
    per step and axis in normalised action units ([-1, 1] spans an axis's bounds); momentum: weight
    of the previous mean / std in each refit (0 = plain CEM); warm_start: start each step from the
    previous plan shifted by one step (else from 0); seed: of the proposer's generator.
    """

    samples: int = field(default=300, metadata={"min": 2, "max": 1_000_000})
    iterations: int = field(default=30, metadata={"min": 1, "max": 10_000})
    elites: int = field(default=30, metadata={"min": 1, "max": 1_000_000})
    init_std: float = field(default=1.0, metadata={"min": 1e-6, "max": 10.0})
    min_std: float = field(default=0.05, metadata={"min": 0.0, "max": 10.0})
    momentum: float = field(default=0.0, metadata={"min": 0.0, "max": 0.99})
    warm_start: bool = True
    seed: int = field(default=0, metadata={"min": 0})

    def __post_init__(self):
        check_bounds(self)
        if self.elites > self.samples:
            raise ValueError(f"CEMConfig.elites={self.elites}: must be <= samples={self.samples}")
        if self.min_std > self.init_std:
            raise ValueError(f"CEMConfig.min_std={self.min_std}: must be <= init_std={self.init_std}")


@dataclass(frozen=True)
class RecoveryConfig:
    """The `social_wm_plus` row's yield, back-off and replanning (socialwm.planner.recovery; ours, not the
    paper's). window_steps / min_progress_m: the robot is stuck when its geodesic distance to the goal
    dropped by less than min_progress_m over the last window_steps; backoff_steps: steps then spent moving
    away from where it got stuck; hold_steps: steps standing still after them; replan: a second detection
    within replan_radius_m of an earlier one removes the map's nodes within block_radius_m of the path's
    point block_ahead_m ahead and follows the geodesic field around them for detour_steps steps, if it is
    at most max_detour_m longer; primitives: score the fixed yield chunks (back off, step aside) beside
    the proposer's, selectable while backing off; yield_move: what those chunks are: 'primitives' (back
    off straight or to a side, step aside) or 'turn_and_walk' (turn toward a free point yield_distance_m
    from where the robot got stuck, beside or behind the blocked way on the map, then walk to it: only
    turning in place and forward moves, which the world model has seen and the camera looks along);
    route_candidates: score the map route follower's chunk (full and half speed) beside the proposer's
    while planning normally; depth_guard: refuse the candidates that walk within guard_distance_m of a
    pedestrian the depth camera saw in the last guard_memory_steps steps (detections matched to the memory
    within guard_assoc_m; socialwm.planner.depth_guard); personal_space_m: a robot that would stand with a
    pedestrian the depth camera saw within this distance gives way instead, turning to look, then walking out of
    it, and near them takes no step outside the camera's view (socialwm.planner.give_way; it reads the depth
    guard's memory, also when depth_guard is off; 0 = never)."""

    window_steps: int = field(default=40, metadata={"min": 2, "max": 10000})
    min_progress_m: float = field(default=0.3, metadata={"min": 0.0, "max": 100.0})
    backoff_steps: int = field(default=6, metadata={"min": 0, "max": 1000})
    hold_steps: int = field(default=4, metadata={"min": 0, "max": 1000})
    replan: bool = True
    replan_radius_m: float = field(default=1.0, metadata={"min": 0.0, "max": 100.0})
    block_ahead_m: float = field(default=0.8, metadata={"min": 0.0, "max": 20.0})
    block_radius_m: float = field(default=0.5, metadata={"min": 0.05, "max": 20.0})
    max_detour_m: float = field(default=15.0, metadata={"min": 0.0, "max": 1000.0})
    detour_steps: int = field(default=150, metadata={"min": 1, "max": 100000})
    primitives: bool = True
    yield_move: str = field(default="primitives", metadata={"choices": ["primitives", "turn_and_walk"]})
    yield_distance_m: float = field(default=0.8, metadata={"min": 0.1, "max": 5.0})
    route_candidates: bool = True
    depth_guard: bool = False
    guard_distance_m: float = field(default=0.7, metadata={"min": 0.0, "max": 5.0})
    guard_memory_steps: int = field(default=8, metadata={"min": 0, "max": 1000})
    guard_assoc_m: float = field(default=0.6, metadata={"min": 0.01, "max": 5.0})
    personal_space_m: float = field(default=0.0, metadata={"min": 0.0, "max": 5.0})

    def __post_init__(self):
        check_bounds(self)
        if self.yield_move != "primitives" and not self.primitives:
            raise ValueError(f"RecoveryConfig.yield_move={self.yield_move!r} fills the yield chunks' slot: "
                             "it needs primitives: true")
