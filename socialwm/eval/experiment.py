"""What stages 06, 07 and 08 share: the fixed episodes, tau, the method list and one goal setting's run.

A stage builds one `EvalSetup` (typed configs, paths, logger), computes tau once with `planner_tau`
and passes both down; nothing here reads params.yaml or calibrates on its own.

Layout (docs/artifacts.md):
    artifacts/<p>/eval/episodes_<family>.json          the fixed test episodes
    artifacts/<p>/eval/planner_calibration.json        tau and how it was chosen
    artifacts/<p>/eval/<goal>/<method>/{metrics.json, episodes.csv, episodes/<id>.npz}
    artifacts/<p>/eval_transfer/final_position/<method>/...   zero-shot transfer family
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from socialwm import io
from socialwm.config import to_dict
from socialwm.eval.config import RL_METHODS
from socialwm.eval.episodes import eval_sim_config, load_or_make_episode_set
from socialwm.eval.goals import IMAGE_GOALS
from socialwm.eval.runner import MethodSpec, evaluate, file_digest

if TYPE_CHECKING:
    from socialwm.encoders.config import EncoderConfig
    from socialwm.eval.config import EvalConfig
    from socialwm.localiser.config import LocaliserConfig
    from socialwm.planner.config import PlannerConfig
    from socialwm.sim.config import SimConfig
    from socialwm.wm.config import WorldModelConfig

TRANSFER_DIR = "eval_transfer"
IMAGE_METHODS = ("social_wm", "social_wm_plus")  # the rows that read goal images (the others follow the route)
CLEARANCE_OFF_DIR = "eval_clearance_off"      # final_position, home, pedestrians without the robot clearance


@dataclass(frozen=True)
class EvalSetup:
    """What a closed-loop evaluation reads: the typed params sections, the collection's JPEG quality,
    artifacts/<profile> (`artifacts`), reports/<profile> (`reports`) and the stage's logger."""

    sim: SimConfig
    encoder: EncoderConfig
    world_model: WorldModelConfig
    planner: PlannerConfig
    eval: EvalConfig
    jpeg_quality: int
    artifacts: Path
    reports: Path
    log: logging.Logger
    localiser: LocaliserConfig | None = None   # Social-WM+'s goal localiser (stage 07 reads it; None elsewhere)

    @classmethod
    def from_params(cls, params, artifacts: Path, reports: Path, log: logging.Logger) -> "EvalSetup":
        """From a stage's params view (it must cover sim, collect, encoder, world_model, planner, eval)."""
        return cls(params["sim"], params["encoder"], params["world_model"], params["planner"], params["eval"],
                   params["collect"].jpeg_quality, Path(artifacts), Path(reports), log,
                   params["localiser"] if "localiser" in params else None)


def thresholds(sim_cfg) -> dict:
    ep = sim_cfg.episode
    return dict(success_radius_m=ep.success_radius_m, collision_dist_m=ep.collision_dist_m,
                personal_space_m=ep.personal_space_m, max_steps=ep.max_steps)


def checkpoints(artifacts: Path) -> dict:
    """{wm_path, cvae_path} under artifacts/<profile>, or FileNotFoundError naming the stage to run."""
    paths = {"wm_path": Path(artifacts) / "train_wm" / "social_wm" / "model.pt",
             "cvae_path": Path(artifacts) / "train_cvae" / "model.pt"}
    for what, path in paths.items():
        if not path.is_file():
            stage = "03 (make train_wm)" if what == "wm_path" else "04 (make train_cvae)"
            raise FileNotFoundError(f"{path}: checkpoint missing; run stage {stage}")
    return {k: str(v) for k, v in paths.items()}


def localiser_checkpoint(artifacts: Path) -> str:
    """artifacts/<profile>/train_cvae/localiser/model.pt (Social-WM+'s goal localiser), or FileNotFoundError."""
    path = Path(artifacts) / "train_cvae" / "localiser" / "model.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: goal-localiser checkpoint missing; run stage 04 (make train_cvae)")
    return str(path)


def rl_checkpoint(artifacts: Path, row: str) -> str:
    """artifacts/<profile>/train_rl/<row>/model.pt, or FileNotFoundError naming the stage to run."""
    path = Path(artifacts) / "train_rl" / row / "model.pt"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint missing; run stage 05 (make train_rl) with '{row}' in "
                                "train_rl.rows")
    return str(path)


def planner_tau(setup: EvalSetup) -> dict:
    """tau for the Social-WM planner: fixed in params, or calibrated on validation chunks (cached in
    artifacts/<p>/eval/planner_calibration.json). Returns {tau, rule, ...}."""
    from socialwm.planner.calibrate import CALIBRATION_FIELDS, calibrate_tau
    from socialwm.wm.data import open_split
    from socialwm.wm.model import load_world_model

    planner = setup.planner
    wm_path = checkpoints(setup.artifacts)["wm_path"]
    key = {"wm": file_digest(wm_path),
           "planner": {k: v for k, v in to_dict(planner).items() if k in CALIBRATION_FIELDS}}
    path = setup.artifacts / "eval" / "planner_calibration.json"
    if path.exists():
        cached = io.read_json(path, "planner calibration")
        if cached.get("key") == key:
            return cached
    setup.log.info("calibrating tau on validation chunks (%s)", planner.tau_rule if planner.tau is None else "fixed")
    wm = load_world_model(wm_path)
    val = open_split(setup.artifacts / "collect", setup.artifacts / "encode_cache", "val")
    result = {**calibrate_tau(wm, val, planner), "key": key}
    io.write_json(path, result)
    return result


def method_specs(setup: EvalSetup, methods, tau: float | None) -> list[MethodSpec]:
    specs = []
    for name in methods:
        if name in ("social_wm", "social_wm_plus"):
            ck = checkpoints(setup.artifacts)
            kwargs = dict(encoder_cfg=setup.encoder, planner_cfg=setup.planner, tau=tau,
                          jpeg_quality=setup.jpeg_quality, **ck)
            if name == "social_wm_plus":            # ours: + route candidates, yield, replanning
                kwargs.update(name=name, recovery_cfg=setup.eval.recovery)
                if setup.localiser is not None:     # image goals (stage 07): placed on the map by the goal localiser
                    kwargs.update(localiser_path=localiser_checkpoint(setup.artifacts), localiser_cfg=setup.localiser,
                                  subgoal_spacing_m=setup.eval.subgoal_spacing_m)
            specs.append(MethodSpec(name, kwargs))
        elif name in RL_METHODS:
            specs.append(MethodSpec(name, dict(checkpoint=rl_checkpoint(setup.artifacts, name))))
        else:
            specs.append(MethodSpec(name))
    return specs


def episodes_for(setup: EvalSetup, family: str, goal: str | None = None) -> list[dict]:
    """The fixed test episodes of a family; for an image goal, the first `eval.image_episodes` of them."""
    ev = setup.eval
    n = ev.episodes if family == "home" else ev.transfer_episodes
    episodes = load_or_make_episode_set(setup.artifacts / "eval" / f"episodes_{family}.json", setup.sim,
                                        family, n, ev.seed)
    if goal in IMAGE_GOALS and ev.image_episodes:
        episodes = episodes[:ev.image_episodes]
    return episodes


def clearance_off(sim: SimConfig) -> SimConfig:
    """The env config whose pedestrians do not stop short of the robot (`humans.robot_clearance_m` 0): they
    walk into a robot that stands still, as if it were not there."""
    return dataclasses.replace(sim, humans=dataclasses.replace(sim.humans, robot_clearance_m=0.0))


def run_goal(setup: EvalSetup, goal: str, family: str, methods: list[MethodSpec], tau: dict,
             pedestrians: str = "default") -> dict[str, dict]:
    """Evaluate every method on one goal setting and family; returns {method: metrics}. tau: `planner_tau`'s
    result, for the report's text. pedestrians 'clearance_off': the same episodes with `clearance_off`'s
    pedestrians, under artifacts/<p>/eval_clearance_off/ (home family)."""
    from socialwm.report.eval import write_eval_report

    ev, sim, planner = setup.eval, setup.sim, setup.planner
    if pedestrians not in ("default", "clearance_off"):
        raise ValueError(f"pedestrians must be 'default' or 'clearance_off', got {pedestrians!r}")
    cfg = eval_sim_config(sim if pedestrians == "default" else clearance_off(sim), family)
    base = "eval" if family == "home" else TRANSFER_DIR
    root = setup.artifacts / (base if pedestrians == "default" else CLEARANCE_OFF_DIR) / goal
    episodes = episodes_for(setup, family, goal)          # the same specs for both pedestrian behaviours
    results, dirs = {}, {}
    for method in methods:
        if goal in IMAGE_GOALS and method.name not in IMAGE_METHODS:
            continue                      # the baselines follow the route; goal images change nothing for them
        out = root / method.name
        results[method.name] = evaluate(method, cfg, episodes, goal, out, ev.subgoal_spacing_m, ev.workers,
                                        planner.num_threads, ev.progress, thresholds(sim),
                                        batch_episodes=ev.batch_episodes)
        dirs[method.name] = out
        m = results[method.name]
        setup.log.info("%s/%s/%s: SR %.3f SPL %.3f PSC %.3f H-Coll %.3f timeout %.3f latency %.1f ms", family, goal,
                       method.name, m["SR"], m["SPL"], m["PSC"], m["H-Coll"], m["timeout"],
                       m["latency_ms"]["median"] or 0)
    settings = {"family / split": f"{family} / test", "episodes": len(episodes),
                "max steps": sim.episode.max_steps, "subgoal spacing [m]": ev.subgoal_spacing_m,
                "planner": f"K={planner.candidates}, fallback {planner.fallback}"
                           + (f", {planner.position_distance} position cost" if goal not in IMAGE_GOALS else "")}
    name = f"eval_{goal}" if family == "home" else f"eval_transfer_{goal}"
    if pedestrians != "default":
        name, settings["pedestrians"] = f"eval_clearance_off_{goal}", "robot_clearance_m 0 (they do not stop short)"
    write_eval_report(setup.reports, goal, family, results, dirs, settings, ev.plot_episodes,
                      sim.episode.collision_dist_m, name=name, differences=differences(setup, len(episodes), tau))
    return results


def differences(setup: EvalSetup, n_episodes: int, tau: dict) -> list[str]:
    """What a reader must know before comparing this run's table with the paper's; tau: `planner_tau`'s result."""
    enc, planner, wm = setup.encoder, setup.planner, setup.world_model
    return [
        "Simulator: our 2D crowd world (pymunk physics, ORCA pedestrians, ray-cast egocentric RGB, procedural "
        "floorplans); the paper uses Habitat 3.0 with Social-HM3D / Social-MP3D scans and humanoid avatars.",
        f"Encoder: frozen {enc.name} at {enc.image_size} px (the paper: DINOv2 ViT-S/14 at 224 px); world model "
        f"M={wm.tokens} x D={wm.dim}, {wm.layers} layers, T={wm.history_len}, H={wm.horizon_len} "
        "(the paper: D=384, 6 layers, T=H=8).",
        f"{n_episodes} fixed test episodes; every rate carries its 95% bootstrap interval.",
        "A* and ORCA follow the geodesic route on the map. ORCA also reads every pedestrian's exact position and "
        "velocity, and our pedestrians are ORCA agents that avoid the robot too, so our ORCA is far stronger than "
        "the paper's (whose humanoids do not reciprocate).",
        f"Social-WM sees only its camera, its pose and the goal. Planner: {planner.proposals()}, "
        f"c_safe residual '{planner.safety_metric}'"
        + (" (the paper's plain xy norm)" if planner.safety_metric == "xy" else
           " (each axis scaled by the ID head's predicted std; the paper uses the plain xy norm)")
        + f", tau = {tau['tau']:.3f} ({tau['rule']}), fallback '{planner.fallback}'.",
        *(["Social-WM+ (ours, not in the paper): the Social-WM row's checkpoints, tau and CVAE, plus two candidates "
           "per step that follow the map's geodesic route (the A* controller run forward, full and half speed; "
           "through the same safety check), a no-progress detector that backs off and holds, and route "
           "replanning around a passage that stays blocked (docs/method.md); on image goals it first places the goal "
           "images on the scene's map (a depth CNN on the RGB view matched to the walls, the route's node images one "
           "after the other from the start) and plans toward that place, never comparing latents with the goal "
           "image."] if "social_wm_plus" in setup.eval.methods
          else []),
        "Position goals' cost: " + ("the Euclidean distance to the (sub)goal, as the paper's eq. 9."
                                    if planner.position_distance == "euclidean" else
                                    "the geodesic distance to the (sub)goal on the scene's map (the map A* and ORCA "
                                    "plan on; walls only, no humans), where the paper's eq. 9 uses the Euclidean "
                                    "distance."),
    ]


def write_summary(path: Path, tau: float, results: dict) -> None:
    """The stage's summary file: tau and {goal: {method: the headline rates}}, merged over the goals an
    earlier run of the stage wrote (`make eval GOAL=...` replays one goal)."""
    previous = io.read_json(path, "stage summary").get("results", {}) if path.exists() else {}
    rates = {goal: {m: {k: r[k] for k in ("episodes", "SR", "SPL", "PSC", "H-Coll", "timeout")} | {
        "latency_ms": r["latency_ms"]["median"]} for m, r in per.items()} for goal, per in results.items()}
    io.write_json(path, {"tau": tau, "results": {**previous, **rates}})
