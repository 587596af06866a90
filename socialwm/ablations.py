"""Stage 08: the paper's four ablations (sections 4.4-4.8), on the main evaluation's test episodes.

- ``goals`` (Table "goal settings"): the four goal settings of stages 06 / 07, read, not rerun.
- ``planners`` (Table "planners", image subgoal): the same world model, safety evaluation and goal
  cost with three proposers: MPC (LeWM-style CEM in latent space), CVAE (the default; stage 07's
  episode logs are reused where the run is identical) and Diffusion Policy (trained here).
- ``realizable_id`` (Table "realizable-action learning", image subgoal, MPC planner as the paper):
  Latent WM (no ID loss, no safety evaluation), + Realizable ID (ID loss, no safety evaluation),
  Social-WM (both; the planners ablation's MPC row, reused).
- ``latent`` (Table "latent representation"): pose-decodability probe and goal ranking on frame
  pairs for the end-to-end LeWM encoder (trained from pixels here) and the frozen encoder.
- ``admission`` (ours, no paper table; not in the default ``ablations.run``): the admissibility rule
  c_safe < tau and the fallback swapped one at a time on ``final_position`` (home): tau at each
  calibration rule on the same validation chunks, every candidate admitted, the other fallback. What
  the safety evaluation costs in time (steps per geodesic metre) against what it buys in collisions.
- ``yield`` (ours, no paper table; not in the default ``ablations.run``): Social-WM+ with each yield move
  (``eval.recovery.yield_move``: the fixed back-off primitives, turn and walk), its depth guard toggled and its
  give-way toggled (``eval.recovery.personal_space_m``) on ``final_position`` (home), each row with its paired
  differences in SR, H-Coll and PSC against the params row on the same episodes.

Layout (docs/artifacts.md):
    artifacts/<p>/ablations/<name>.json        {row name as the paper writes it: metrics}
    artifacts/<p>/ablations/<name>.meta.json   goal, episodes, settings, notes
    artifacts/<p>/ablations/<name>/<row>/      episode logs of the closed-loop rows
    artifacts/<p>/ablations/diffusion/         the Diffusion Policy checkpoint (planners)
    artifacts/<p>/ablations/latent/            the LeWM encoders (latent)
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from socialwm import io
from socialwm.config import to_dict
from socialwm.errors import ArtifactError
from socialwm.eval.config import ABLATIONS, AblationsConfig  # noqa: F401  (ABLATIONS: stage 08 reads it here)
from socialwm.eval.goals import SETTINGS
from socialwm.planner.config import FALLBACK_LABELS

if TYPE_CHECKING:
    from socialwm.diffusion.config import DiffusionConfig, TrainDiffusionConfig
    from socialwm.eval.experiment import EvalSetup
    from socialwm.latent.config import LatentAblationConfig
CLOSED_LOOP = ("planners", "realizable_id")
ADMISSION_GOAL = "final_position"     # position goals: the setting where the planner reaches its goals
YIELD_METHOD = "social_wm_plus"
YIELD_LABELS = {"primitives": "back-off primitives", "turn_and_walk": "turn and walk"}
TURN_AND_WALK_BACKOFF_STEPS = 12      # turning a quarter turn (about 5 steps) and walking 0.8 m (4) fit in it
TAU_RULE_LABELS = {"blocked_recall": "blocked recall", "youden": "Youden's point", "free_quantile": "free quantile"}


def slug(row: str) -> str:
    """Folder name of a table row: 'Diffusion Policy' -> 'diffusion_policy', '+ Realizable ID' -> 'realizable_id'."""
    return re.sub(r"[^a-z0-9]+", "_", row.lower()).strip("_")


# ---- rows ------------------------------------------------------------------------------------
def goals_rows(artifacts: Path) -> tuple[dict, dict]:
    """The four goal settings' Social-WM metrics of stages 06 / 07, read from artifacts/<p>/eval/."""
    rows, episodes = {}, {}
    for goal in SETTINGS:
        path = Path(artifacts) / "eval" / goal.name / "social_wm" / "metrics.json"
        if not path.is_file():
            number = "05" if goal.stage == "eval_position" else "06"
            raise ArtifactError(f"{path}: missing; run stage {number} (make eval GOAL={goal.name})")
        rows[goal.label] = io.read_json(path, "eval metrics")
        episodes.setdefault(goal.target, set()).add(rows[goal.label]["episodes"])
    counts = sorted({n for ns in episodes.values() for n in ns}, reverse=True)
    n_episodes = counts[0] if len(counts) == 1 else \
        " / ".join(f"{'-'.join(map(str, sorted(ns, reverse=True)))} ({kind} goals)" for kind, ns in episodes.items())
    meta = {"goal": "all four", "episodes": n_episodes, "settings": {"source": "stages 06 and 07 (not rerun)"},
            "notes": ["Social-WM with the same world model, CVAE proposer and safety evaluation in every row."]}
    return rows, meta


def _social_wm_spec(setup: EvalSetup, name: str, tau, wm_variant: str = "social_wm", **extra):
    from socialwm.eval.experiment import method_specs
    from socialwm.eval.runner import MethodSpec

    base = method_specs(setup, ["social_wm"], tau)[0]
    kwargs = dict(base.kwargs, tau=tau, **extra)
    if wm_variant != "social_wm":
        path = setup.artifacts / "train_wm" / wm_variant / "model.pt"
        if not path.is_file():
            raise ArtifactError(f"{path}: missing; stage 03 trains it when train_wm.variants lists '{wm_variant}'")
        kwargs["wm_path"] = str(path)
    return MethodSpec(name, kwargs)


def diffusion_checkpoint(setup: EvalSetup, out_dir: Path, model_cfg: DiffusionConfig,
                         train_cfg: TrainDiffusionConfig) -> str:
    """Train the Diffusion Policy proposer once per (world model, configs) under out_dir/diffusion;
    returns its checkpoint."""
    from socialwm.diffusion.train import train_diffusion
    from socialwm.eval.experiment import checkpoints
    from socialwm.eval.runner import file_digest

    wm_path = checkpoints(setup.artifacts)["wm_path"]
    out = Path(out_dir) / "diffusion"
    key = {"wm": file_digest(wm_path), "diffusion": to_dict(model_cfg), "train": to_dict(train_cfg)}
    done = out / "key.json"
    if not (done.is_file() and io.read_json(done, "diffusion key") == key and (out / "model.pt").is_file()):
        setup.log.info("training the Diffusion Policy proposer")
        train_diffusion(setup.artifacts / "collect", setup.artifacts / "encode_cache", wm_path, out, model_cfg,
                        train_cfg, progress=train_cfg.progress, log=setup.log)
        io.write_json(done, key)
    return str(out / "model.pt")


def planner_specs(setup: EvalSetup, cfg: AblationsConfig, tau: float, out_dir: Path,
                  diffusion: tuple[DiffusionConfig, TrainDiffusionConfig]) -> dict:
    from socialwm.eval.experiment import method_specs

    return {"MPC": _social_wm_spec(setup, "mpc", tau, proposer="cem", cem_cfg=cfg.cem),
            "CVAE": method_specs(setup, ["social_wm"], tau)[0],          # stage 07's run: its logs are reused
            "Diffusion Policy": _social_wm_spec(setup, "diffusion_policy", tau, proposer="diffusion",
                                                diffusion_path=diffusion_checkpoint(setup, out_dir, *diffusion))}


def realizable_id_specs(setup: EvalSetup, cfg: AblationsConfig, tau: float) -> dict:
    mpc = dict(proposer="cem", cem_cfg=cfg.cem)
    return {"Latent WM": _social_wm_spec(setup, "mpc_latent_wm", None, wm_variant="latent_wm", **mpc),
            "+ Realizable ID": _social_wm_spec(setup, "mpc_no_safety", None, **mpc),
            "Social-WM": _social_wm_spec(setup, "mpc", tau, **mpc)}          # the planners ablation's MPC row


def closed_loop_rows(name: str, cfg: AblationsConfig, setup: EvalSetup, tau: float, out_dir: Path,
                     diffusion: tuple[DiffusionConfig, TrainDiffusionConfig]) -> tuple[dict, dict]:
    """The planners or realizable_id rows, played on the main evaluation's episodes of `cfg.goal`."""
    from socialwm.eval.episodes import eval_sim_config
    from socialwm.eval.experiment import episodes_for, thresholds
    from socialwm.eval.runner import evaluate

    ev, sim, planner = setup.eval, setup.sim, setup.planner
    specs = planner_specs(setup, cfg, tau, out_dir, diffusion) if name == "planners" else \
        realizable_id_specs(setup, cfg, tau)
    episodes = episodes_for(setup, "home", cfg.goal)       # the main evaluation's episodes of that goal
    episodes = episodes[:cfg.episodes] if cfg.episodes else episodes
    # identical runs elsewhere (stage 07, the other closed-loop ablation) are copied, not replayed
    reuse = [setup.artifacts / "eval" / cfg.goal / "social_wm"] + \
            [Path(out_dir) / other / "mpc" for other in CLOSED_LOOP if other != name]
    rows = {}
    for row, spec in specs.items():
        rows[row] = evaluate(spec, eval_sim_config(sim, "home"), episodes, cfg.goal, Path(out_dir) / name / slug(row),
                             ev.subgoal_spacing_m, ev.workers, planner.num_threads, ev.progress,
                             thresholds(sim), reuse_from=reuse, batch_episodes=ev.batch_episodes)
        m = rows[row]
        setup.log.info("%s/%s: SR %.3f SPL %.3f PSC %.3f H-Coll %.3f latency %.1f ms", name, row, m["SR"], m["SPL"],
                       m["PSC"], m["H-Coll"], m["latency_ms"]["median"] or 0)
    settings = {"goal": cfg.goal, "episodes": len(episodes), "candidates K": planner.candidates,
                "tau": round(tau, 4), "safety metric": planner.safety_metric,
                "CEM (samples / iterations / elites)": f"{cfg.cem.samples} / {cfg.cem.iterations} / {cfg.cem.elites}"}
    notes = [f"The first {len(episodes)} of the fixed home test episodes, the same for every row."]
    if name == "planners":
        notes.append("Latency: median planning step on this machine (encoder included), every row measured by the "
                     "same evaluation code; the CVAE row's logs are stage 07's where the run is identical.")
        if ev.batch_episodes > 1:
            notes.append(f"{ev.batch_episodes} episodes per worker stepped in lockstep: an episode's step latency "
                         "is the lockstep step's wall time divided by its episodes (`make bench` times batch 1).")
    else:
        notes.append("Rows without safety evaluation admit every candidate (tau = none); 'Latent WM' plans on the "
                     "world model trained without the ID loss (train_wm variant latent_wm).")
    return rows, {"goal": cfg.goal, "episodes": len(episodes), "settings": settings, "notes": notes}


def validation_chunk_costs(setup: EvalSetup):
    """(c_safe, blocked) of the validation chunks tau is calibrated on (socialwm.planner.calibrate)."""
    from socialwm.eval.experiment import checkpoints
    from socialwm.planner.calibrate import chunk_safety_costs
    from socialwm.wm.data import open_split
    from socialwm.wm.model import load_world_model

    wm = load_world_model(checkpoints(setup.artifacts)["wm_path"])
    val = open_split(setup.artifacts / "collect", setup.artifacts / "encode_cache", "val")
    return chunk_safety_costs(wm, val, setup.planner.calibration_chunks, metric=setup.planner.safety_metric)


def _rule_label(rule: str, planner) -> str:
    q = {"free_quantile": planner.tau_free_quantile, "blocked_recall": planner.tau_blocked_recall}.get(rule)
    return TAU_RULE_LABELS[rule] + (f" {q:g}" if q is not None else "")


def admission_specs(setup: EvalSetup, cfg: AblationsConfig, tau: dict, c_safe, blocked) -> dict:
    """{row: (MethodSpec, operating point)}: the stage's own tau (stage 06's run, reused), tau at each other
    calibration rule, every candidate admitted, and the other fallback at the stage's tau."""
    import dataclasses

    from socialwm.eval.experiment import method_specs
    from socialwm.eval.runner import MethodSpec
    from socialwm.planner.calibrate import TAU_RULES, pick_tau

    planner = setup.planner
    base = method_specs(setup, [cfg.admission_method], tau["tau"])[0]
    point = {k: tau.get(k) for k in ("tau", "reject_free", "reject_blocked")}
    own = "fixed in params" if planner.tau is not None else _rule_label(planner.tau_rule, planner)
    rows = {f"{own} (params)": (base, dict(point, fallback=planner.fallback))}
    for rule in TAU_RULES:
        if planner.tau is None and rule == planner.tau_rule:
            continue
        op = pick_tau(c_safe, blocked, rule, planner.tau_free_quantile, planner.tau_blocked_recall)
        spec = base if op["tau"] == tau["tau"] else \
            MethodSpec(f"{base.name}_tau_{rule}", dict(base.kwargs, tau=op["tau"]))   # the same tau: one run
        rows[_rule_label(rule, planner)] = (spec, dict({k: op[k] for k in point}, fallback=planner.fallback))
    rows["every candidate admitted"] = (MethodSpec(f"{base.name}_admit_all", dict(base.kwargs, tau=None)),
                                        dict(tau=None, reject_free=0.0, reject_blocked=0.0, fallback=None))
    other = "min_residual" if planner.fallback == "wait" else "wait"
    rows[f"fallback: {FALLBACK_LABELS[other]}"] = (
        MethodSpec(f"{base.name}_fallback_{other}",
                   dict(base.kwargs, planner_cfg=dataclasses.replace(planner, fallback=other))),
        dict(point, fallback=other))
    return rows


def steps_per_metre(run_dir: Path) -> float | None:
    """Median steps per geodesic metre over an evaluation run's successful episodes (its episodes.csv)."""
    import pandas as pd

    df = pd.read_csv(Path(run_dir) / "episodes.csv")
    ok = df[df["success"].astype(bool)]
    return float((ok["steps"] / ok["geodesic_length_m"]).median()) if len(ok) else None


def admission_rows(cfg: AblationsConfig, setup: EvalSetup, tau: dict, out_dir: Path) -> tuple[dict, dict]:
    from socialwm.eval.episodes import eval_sim_config
    from socialwm.eval.experiment import episodes_for, thresholds
    from socialwm.eval.runner import evaluate

    ev, sim = setup.eval, setup.sim
    episodes = episodes_for(setup, "home", ADMISSION_GOAL)
    episodes = episodes[:cfg.admission_episodes] if cfg.admission_episodes else episodes
    c_safe, blocked = validation_chunk_costs(setup)
    reuse = [setup.artifacts / "eval" / ADMISSION_GOAL / cfg.admission_method]
    rows = {}
    for row, (spec, point) in admission_specs(setup, cfg, tau, c_safe, blocked).items():
        run_dir = Path(out_dir) / "admission" / slug(row)
        m = evaluate(spec, eval_sim_config(sim, "home"), episodes, ADMISSION_GOAL, run_dir, ev.subgoal_spacing_m,
                     ev.workers, setup.planner.num_threads, ev.progress, thresholds(sim), reuse_from=reuse,
                     batch_episodes=ev.batch_episodes)
        rows[row] = dict(m, **point, steps_per_m=steps_per_metre(run_dir))
        setup.log.info("admission/%s: SR %.3f H-Coll %.3f timeout %.3f, %.1f steps/m", row, m["SR"], m["H-Coll"],
                       m["timeout"], rows[row]["steps_per_m"] or float("nan"))
    settings = {"method": cfg.admission_method, "goal": ADMISSION_GOAL, "episodes": len(episodes),
                "candidates K": setup.planner.candidates, "safety metric": setup.planner.safety_metric,
                "validation chunks": int(len(c_safe))}
    notes = [f"The first {len(episodes)} of the fixed home test episodes, the same for every row; the params row is "
             "stage 06's run (its logs are reused). Reject rates: shares of the validation chunks (free / blocked "
             "by the keep-out gate) with c_safe >= tau; steps per metre: median over the successful episodes of "
             "steps / geodesic start-goal distance."]
    return rows, {"goal": ADMISSION_GOAL, "episodes": len(episodes), "settings": settings, "notes": notes}


def yield_rows(cfg: AblationsConfig, setup: EvalSetup, tau: dict, out_dir: Path) -> tuple[dict, dict]:
    """Social-WM+ with each yield move on the home `final_position` episodes, and the params' move with the depth
    guard toggled and with the give-way toggled (`personal_space_m`: off, or the metric's personal space); the
    params row is stage 06's run (its logs reused), the other move's row backs off for at least
    TURN_AND_WALK_BACKOFF_STEPS when it turns and walks. Each row carries `steps_per_m` and, but the params row,
    `paired` (SR, H-Coll, PSC: mean difference to the params row over the episodes both played, with its 95%
    paired bootstrap interval)."""
    import dataclasses

    from socialwm.eval.episodes import eval_sim_config
    from socialwm.eval.experiment import episodes_for, method_specs, thresholds
    from socialwm.eval.runner import MethodSpec, evaluate
    from socialwm.report.rl import paired_difference

    ev, sim = setup.eval, setup.sim
    base = method_specs(setup, [YIELD_METHOD], tau["tau"])[0]
    own = ev.recovery.yield_move
    specs = {f"{YIELD_LABELS[own]} (params)": (base, ev.recovery)}
    for move in YIELD_LABELS:
        if move == own:
            continue
        rec = dataclasses.replace(ev.recovery, yield_move=move)
        if move == "turn_and_walk":
            rec = dataclasses.replace(rec, backoff_steps=max(rec.backoff_steps, TURN_AND_WALK_BACKOFF_STEPS))
        specs[YIELD_LABELS[move]] = (MethodSpec(f"{base.name}_yield_{move}", dict(base.kwargs, recovery_cfg=rec)), rec)
    guard = "no depth guard" if ev.recovery.depth_guard else "with the depth guard"   # the params' move, toggled
    rec = dataclasses.replace(ev.recovery, depth_guard=not ev.recovery.depth_guard)
    specs[f"{YIELD_LABELS[own]}, {guard}"] = (MethodSpec(f"{base.name}_guard_{int(rec.depth_guard)}",
                                                         dict(base.kwargs, recovery_cfg=rec)), rec)
    space = 0.0 if ev.recovery.personal_space_m > 0 else sim.episode.personal_space_m  # the give-way, toggled
    rec = dataclasses.replace(ev.recovery, personal_space_m=space)
    label = f"gives way at {space:g} m" if space > 0 else "no give-way"
    specs[f"{YIELD_LABELS[own]}, {label}"] = (MethodSpec(f"{base.name}_give_way_{int(space > 0)}",
                                                         dict(base.kwargs, recovery_cfg=rec)), rec)
    episodes = episodes_for(setup, "home", ADMISSION_GOAL)
    episodes = episodes[:cfg.yield_episodes] if cfg.yield_episodes else episodes
    reuse = [setup.artifacts / "eval" / ADMISSION_GOAL / YIELD_METHOD]
    rows, first = {}, None
    for row, (spec, rec) in specs.items():
        run_dir = Path(out_dir) / "yield" / slug(row)
        m = evaluate(spec, eval_sim_config(sim, "home"), episodes, ADMISSION_GOAL, run_dir, ev.subgoal_spacing_m,
                     ev.workers, setup.planner.num_threads, ev.progress, thresholds(sim), reuse_from=reuse,
                     batch_episodes=ev.batch_episodes)
        rows[row] = dict(m, yield_move=rec.yield_move, backoff_steps=rec.backoff_steps, depth_guard=rec.depth_guard,
                         personal_space_m=rec.personal_space_m, steps_per_m=steps_per_metre(run_dir))
        if first is None:
            first = run_dir
        else:
            rows[row]["paired"] = {name: paired_difference(run_dir, first, key)
                                   for name, key in (("SR", "success"), ("H-Coll", "collision"), ("PSC", "psc"))}
        setup.log.info("yield/%s: SR %.3f H-Coll %.3f PSC %.3f", row, m["SR"], m["H-Coll"], m["PSC"])
    settings = {"method": YIELD_METHOD, "goal": ADMISSION_GOAL, "episodes": len(episodes),
                "hold_steps": ev.recovery.hold_steps, "window_steps": ev.recovery.window_steps,
                "yield_distance_m": ev.recovery.yield_distance_m}
    notes = [f"The first {len(episodes)} of the fixed home test episodes, the same for every row; the params row is "
             "stage 06's run (its logs are reused). Paired differences: the row minus the params row over the same "
             "episodes, 95% bootstrap interval resampling the episodes together; steps per metre: median over "
             "the successful episodes of steps / geodesic start-goal distance."]
    return rows, {"goal": ADMISSION_GOAL, "episodes": len(episodes), "settings": settings, "notes": notes}


def latent_rows(setup: EvalSetup, lat: LatentAblationConfig, out_dir: Path) -> tuple[dict, dict]:
    from socialwm.latent.ablation import run_latent_ablation

    out = Path(out_dir) / "latent"
    r = setup.sim.robot
    rows = run_latent_ablation(setup.artifacts / "collect", setup.artifacts / "encode_cache", out, lat, setup.encoder,
                               action_low=r.action_low, action_high=r.action_high)
    done = io.read_json(out / "meta.json", "latent ablation meta") if (out / "meta.json").is_file() else {}
    notes = [f"Pose probe: {'kernel (RBF)' if lat.probe_kernel == 'rbf' else 'linear'} ridge regression on "
             f"[z_i, z_j] ({lat.pair_features}), fit on train-split frame pairs, scored on val-split pairs (other "
             "scenes); goal ranking over frames of the goal's val episode (cost = -cosine of the flattened latents); "
             "the same pairs and goals for every row."]
    notes += [f"{row}: skipped ({why})" for row, why in (done.get("skipped") or {}).items()]
    keys = ("image_size", "patch_size", "dim", "depth", "latent_dim", "tokens", "epochs", "max_train_minutes",
            "pair_gaps", "probe_train_pairs", "probe_val_pairs", "pair_features", "probe_kernel", "goals",
            "goal_candidates", "candidate_source", "candidate_min_gap")
    return rows, {"settings": {k: v for k, v in to_dict(lat).items() if k in keys}, "notes": notes}


def run_ablation(name: str, cfg: AblationsConfig, setup: EvalSetup, tau: dict, out_dir: Path,
                 diffusion: tuple[DiffusionConfig, TrainDiffusionConfig], latent: LatentAblationConfig) -> dict:
    """Run one ablation; write out_dir/<name>.json and .meta.json; return its rows. tau: the stage's
    calibration (socialwm.eval.experiment.planner_tau); diffusion: the planners ablation's (model, training)
    configs; latent: the latent ablation's config."""
    if name == "goals":
        rows, meta = goals_rows(setup.artifacts)
    elif name in CLOSED_LOOP:
        rows, meta = closed_loop_rows(name, cfg, setup, tau["tau"], out_dir, diffusion)
    elif name == "admission":
        rows, meta = admission_rows(cfg, setup, tau, out_dir)
    elif name == "yield":
        rows, meta = yield_rows(cfg, setup, tau, out_dir)
    else:
        rows, meta = latent_rows(setup, latent, out_dir)
    io.write_json(Path(out_dir) / f"{name}.json", rows)
    io.write_json(Path(out_dir) / f"{name}.meta.json", meta)
    return rows
