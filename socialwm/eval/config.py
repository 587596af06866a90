"""Typed configs of the closed-loop evaluation (stages 06 / 07) and of the ablations run on it (stage 08).

Bounds live in ``field(metadata=...)`` and are validated by the params loader and ``__post_init__``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.eval.goals import GOALS
from socialwm.planner.config import CEMConfig, RecoveryConfig
from socialwm.schema import check_bounds

METHODS = ("social_wm", "social_wm_plus", "astar", "orca", "ppo_pointnav", "falcon", "navthinker")
RL_METHODS = ("ppo_pointnav", "falcon", "navthinker")   # trained by stage 05 (socialwm.rl)
ABLATIONS = ("goals", "planners", "realizable_id", "latent", "admission", "yield")
PAPER_ABLATIONS = ABLATIONS[:4]     # the paper's four; `admission` and `yield` are ours (docs/method.md), on demand
ADMISSION_METHODS = ("social_wm", "social_wm_plus")


@dataclass(frozen=True)
class EvalConfig:
    """Closed-loop evaluation (no keep-out gate; docs/metrics.md).

    episodes: fixed test episodes of the home family's test split (the same for every method and
    goal setting; episode i uses seed 10000 * (seed + 1) + i and test scene i mod sim.n_scenes, as the
    stage-01 difficulty calibration does); transfer_episodes: the same on the transfer family's test
    split (0 = skip the zero-shot transfer run); image_episodes: the first N of the home episodes for
    the image goals (final_image, image_subgoal; 0 = all `episodes`), whose planning steps cost the
    most since most of their episodes run to the step limit; methods: which to run; subgoal_spacing_m: arc
    length between topological-memory nodes; workers: processes (0 = one per core); batch_episodes:
    episodes each process steps in lockstep, batching the encoder and the world model across them
    (1 = one at a time; the logs equal the one-at-a-time ones up to float rounding; docs/method.md);
    plot_episodes: episodes per method drawn in the report's top-down figure; recovery: the settings of
    the `social_wm_plus` row (Social-WM with yield, back-off and route replanning; ours, not the paper's;
    position goals only); clearance_off: stage 06 also plays final_position on the home episodes with
    pedestrians that do not stop short of the robot (`sim.humans.robot_clearance_m` 0), for the report's
    pedestrian-behaviour table.

    Image-goal diagnostics (stage 07, socialwm/eval/diagnostics.py; docs/metrics.md): diag_radii_m: the
    wider radii of the closest-approach SR (the headline SR keeps sim.episode.success_radius_m);
    diag_landscape_episodes: test routes whose goal and `diag_landscape_nodes` intermediate nodes get a
    goal-cost landscape (0 = none), views on a `diag_step_m` grid within `diag_radius_m` of the node at
    the node's yaw + each of `diag_yaws_deg`; diag_costs: the costs scored (socialwm.eval.landscape.COSTS);
    diag_spaces: the latent spaces ('encoder' tokens, 'planner' latents after the projector);
    diag_states: logged planning steps per image goal whose K candidates are ranked three ways (0 =
    none); diag_route_states: on-route states where fixed chunks are ranked on each stage-03 world model's
    imagination and on the true views (socialwm.eval.route_chunks; 0 = none); diag_batch: views per
    encoder batch; diag_bootstrap: resamples of the landscape's and the rankings' intervals (the SR rates
    use metrics.json's resampling).
    """

    episodes: int = field(default=100, metadata={"min": 1, "max": 100000})
    transfer_episodes: int = field(default=100, metadata={"min": 0, "max": 100000})
    image_episodes: int = field(default=0, metadata={"min": 0, "max": 100000})
    methods: tuple[str, ...] = field(default=METHODS)
    subgoal_spacing_m: float = field(default=1.0, metadata={"min": 0.1, "max": 20.0})
    seed: int = field(default=0, metadata={"min": 0})
    workers: int = field(default=0, metadata={"min": 0, "max": 256})
    batch_episodes: int = field(default=1, metadata={"min": 1, "max": 256})
    plot_episodes: int = field(default=4, metadata={"min": 0, "max": 64})
    progress: bool = True
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    clearance_off: bool = True
    diag_radii_m: tuple[float, ...] = (0.5, 1.0)
    diag_landscape_episodes: int = field(default=1, metadata={"min": 0, "max": 10000})
    diag_landscape_nodes: int = field(default=1, metadata={"min": 0, "max": 1000})
    diag_radius_m: float = field(default=2.0, metadata={"min": 0.1, "max": 10.0})
    diag_step_m: float = field(default=0.4, metadata={"min": 0.05, "max": 5.0})
    diag_yaws_deg: tuple[float, ...] = (-45.0, 0.0, 45.0)
    diag_costs: tuple[str, ...] = ("cosine_flat", "cosine_token", "mse")
    diag_spaces: tuple[str, ...] = ("encoder", "planner")
    diag_states: int = field(default=8, metadata={"min": 0, "max": 100000})
    diag_route_states: int = field(default=20, metadata={"min": 0, "max": 100000})
    diag_batch: int = field(default=64, metadata={"min": 1, "max": 4096})
    diag_bootstrap: int = field(default=1000, metadata={"min": 1, "max": 100000})

    def __post_init__(self):
        check_bounds(self)
        from socialwm.eval.landscape import COSTS

        for name in self.diag_costs:
            if name not in COSTS:
                raise ValueError(f"EvalConfig.diag_costs: unknown cost {name!r} (choose from {', '.join(COSTS)})")
        for name in self.diag_spaces:
            if name not in ("encoder", "planner"):
                raise ValueError(f"EvalConfig.diag_spaces: unknown space {name!r} (choose from encoder, planner)")
        if any(not (r > 0) for r in self.diag_radii_m):
            raise ValueError(f"EvalConfig.diag_radii_m must be > 0, got {self.diag_radii_m}")
        if self.image_episodes > self.episodes:
            raise ValueError(f"EvalConfig.image_episodes ({self.image_episodes}) must not exceed episodes "
                             f"({self.episodes}): the image goals play the first N of the home episodes")
        for m in self.methods:
            if m not in METHODS:
                raise ValueError(f"EvalConfig.methods: unknown method {m!r} (choose from {', '.join(METHODS)})")
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ValueError("EvalConfig.methods must name each method once, at least one")


@dataclass(frozen=True)
class AblationsConfig:
    """Stage 08. run: which ablations (in order; `latent` needs no closed loop); goal: the goal setting
    of the planners and realizable_id ablations (the paper: image_subgoal); episodes: the first N of
    the main evaluation's home test episodes of that goal (0 = all it plays: `eval.episodes`, or
    `eval.image_episodes` for an image goal); cem: the MPC planner (LeWM's CEM).

    admission (not in the paper, not in the default `run`; `make ablation NAME=admission`): the admissibility
    rule of c_safe < tau and the fallback, swapped one at a time for `admission_method` on `final_position`
    (home), the first `admission_episodes` of the main evaluation's episodes (0 = all `eval.episodes`).

    yield (ours, on demand; `make ablation NAME=yield`): Social-WM+ with each `eval.recovery.yield_move` on
    `final_position` (home), the first `yield_episodes` of the main evaluation's episodes (0 = all), with the
    paired differences of each row against the params row on the same episodes."""

    run: list[str] = field(default_factory=lambda: list(PAPER_ABLATIONS))
    goal: str = field(default="image_subgoal", metadata={"choices": list(GOALS)})
    episodes: int = field(default=0, metadata={"min": 0})
    cem: CEMConfig = field(default_factory=CEMConfig)
    admission_method: str = field(default="social_wm", metadata={"choices": list(ADMISSION_METHODS)})
    admission_episodes: int = field(default=0, metadata={"min": 0})
    yield_episodes: int = field(default=0, metadata={"min": 0})

    def __post_init__(self):
        check_bounds(self)
        unknown = [name for name in self.run if name not in ABLATIONS]
        if unknown:
            raise ValueError(f"run: unknown ablation(s) {unknown}; choose from {list(ABLATIONS)}")
