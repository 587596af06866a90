"""Image-goal diagnostics (stage 07, docs/metrics.md): why image-goal episodes fail, from their logs.

Four parts, each written to artifacts/<p>/eval_image/diagnostics.json:

- approach: per goal setting and method, the episodes' closest approach to the final goal, the SR
  within wider radii and the progress along the topological memory's nodes, from the npz logs
  (`socialwm.metrics.approach_from_npz`);
- landscape: the goal-cost landscape of real views around the goal and some node images of the test
  routes (`socialwm.eval.landscape`), in the frozen encoder's token space and in the planner's latent
  space (the world model's projector only);
- ranking: at a sample of logged closed-loop steps of the Social-WM episodes, K candidates proposed
  as the planner does and ranked three ways: the planner's image cost on the world model's imagined
  latents, the same cost on the views truly rendered at the candidate's kinematically integrated
  poses (a static scene: no pedestrians), and the oracle (the geodesic progress of the end pose
  toward the subgoal). The planner's latent history is rebuilt by replaying the episode in the env
  with its logged actions (the env replays an episode exactly; the replay's largest pose deviation
  from the log is reported); the candidates are fresh draws (the planner's own draws are not logged);
- route_chunks: fixed chunks at ideal on-route states, ranked on each stage-03 world model's
  imagination and on the true views (`socialwm.eval.route_chunks`): the world model in isolation.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.eval import landscape, route_chunks
from socialwm.eval.goals import SUBGOAL_GOALS
from socialwm.metrics import aggregate_approach, approach_from_npz, bootstrap_ci, progress_curve

SPACES = ("encoder", "planner")
PAIRS = (("imagined", "rendered"), ("imagined", "oracle"), ("rendered", "oracle"))


def episode_logs(eval_dir: Path) -> list[Path]:
    """The npz logs of one method's run, sorted by episode id."""
    return sorted((Path(eval_dir) / "episodes").glob("*.npz"))


# ---- approach -------------------------------------------------------------------------------------
def approach(eval_dir: Path, thresholds: dict, spacing_m: float, radii_m, n_boot: int = 1000, seed: int = 0) -> dict:
    """One method's run: `aggregate_approach` rates plus the mean share of route nodes passed per frame
    (progress_curve, up to max_steps) and the count of steps whose logged subgoal differs from the replayed
    memory's (0 expected)."""
    rows = [approach_from_npz(p, spacing_m, radii_m, **thresholds) for p in episode_logs(eval_dir)]
    if not rows:
        return {"episodes": 0}
    out = aggregate_approach(rows, radii_m, n_boot, seed)
    out["closest_goal_m_per_episode"] = [float(r["closest_goal_m"]) for r in rows]
    curve = progress_curve([r["progress"] for r in rows], [r["success"] for r in rows], thresholds["max_steps"])
    out["progress_curve"] = [round(float(v), 5) for v in curve]
    out["final_progress"] = float(np.mean([1.0 if r["success"] else r["progress"][-1] for r in rows]))
    if any("subgoal_index_mismatch" in r for r in rows):
        out["subgoal_index_mismatch_steps"] = int(sum(r.get("subgoal_index_mismatch", 0) for r in rows))
    return out


# ---- encode functions ---------------------------------------------------------------------------
def space_encoders(policy) -> dict:
    """{space: images (B, H, W, 3) uint8 -> (B, M, D)}: 'encoder' the frozen encoder's tokens (fp16 as the
    cache holds them, after the planner's JPEG round trip), 'planner' those through the world model's
    projector (what the planner compares)."""
    @torch.inference_mode()
    def tokens(images):
        frames = np.stack([policy._jpeg(im) for im in images])
        return policy.encoder(policy.encoder.preprocess(frames)).to(torch.float16).float()

    return {"encoder": tokens, "planner": policy.encode_images}


def _nodes_to_probe(memory, n_nodes: int) -> list[int]:
    """The goal (last node) and n_nodes intermediate nodes (1 .. N-2) spread evenly along the route."""
    inner = np.arange(1, len(memory) - 1)
    if n_nodes and len(inner):
        inner = inner[np.unique(np.linspace(0, len(inner) - 1, min(n_nodes, len(inner))).round().astype(int))]
    else:
        inner = inner[:0]
    return [int(i) for i in inner] + [len(memory) - 1]


def landscapes(logs: list[Path], sim_cfg, encoders: dict, ev, spacing_m: float) -> dict:
    """The cost landscape over the first `ev.diag_landscape_episodes` logs' routes: {space: {cost:
    `landscape.aggregate`}} plus the per-node summaries."""
    from socialwm.eval.topomap import TopologicalMemory, render_node_images
    from socialwm.sim.geodesic import get_grid
    from socialwm.sim.scene import scene_from_id

    per = {s: {c: [] for c in ev.diag_costs} for s in ev.diag_spaces}
    nodes_meta = []
    for path in logs[:ev.diag_landscape_episodes]:
        log = io.load_npz(path, "episode log", keys=("route", "scene"))
        scene = scene_from_id(str(log["scene"]))
        memory = TopologicalMemory.from_route(log["route"], spacing_m)
        grid = get_grid(scene, sim_cfg.robot.radius_m, sim_cfg.grid_res_m)
        node_images = render_node_images(memory, scene, sim_cfg.camera, scene.family)
        for k in _nodes_to_probe(memory, ev.diag_landscape_nodes):
            pose = memory.node_poses[k]
            poses = landscape.grid_poses(pose, ev.diag_radius_m, ev.diag_step_m, ev.diag_yaws_deg,
                                         lambda xy, g=grid: g.is_free(xy, component=True))
            views = landscape.render_views(poses, scene, sim_cfg.camera, scene.family)
            nodes_meta.append({"episode": path.stem, "node": k, "goal": k == len(memory) - 1, "views": len(poses)})
            for space in ev.diag_spaces:
                fn = encoders[space]
                z_goal = fn(node_images[k:k + 1])[0].float().cpu()
                z = landscape.encode(views, fn, ev.diag_batch)
                for name, c in landscape.costs(z, z_goal, ev.diag_costs).items():
                    per[space][name].append(landscape.summarize(c, poses, pose))
    summary = {s: {c: landscape.aggregate(v, ev.diag_bootstrap, ev.seed) for c, v in costs.items()}
               for s, costs in per.items()}
    return {"nodes": nodes_meta, "summary": summary, "per_node": per,
            "grid": {"radius_m": ev.diag_radius_m, "step_m": ev.diag_step_m, "yaws_deg": list(ev.diag_yaws_deg)}}


# ---- candidate ranking ----------------------------------------------------------------------------
def sample_states(logs: list[Path], n: int, seed: int) -> dict[Path, list[int]]:
    """{log: sorted planning steps}: n of all logged planning steps (t = 0 .. T-1), drawn without
    replacement from a seeded generator."""
    pairs = []
    for path in logs:
        t_max = io.load_npz(path, "episode log", keys=("actions",))["actions"].shape[0]
        pairs += [(path, t) for t in range(t_max)]
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(pairs), size=min(n, len(pairs)), replace=False) if pairs else []
    out: dict[Path, list[int]] = {}
    for i in sorted(int(i) for i in pick):
        out.setdefault(pairs[i][0], []).append(pairs[i][1])
    return out


def replay_frames(env, spec: dict, actions: np.ndarray, upto: int) -> tuple[list[np.ndarray], np.ndarray]:
    """The observations rgb of frames 0..upto of an episode replayed with its logged actions, and the
    replayed robot poses (upto+1, 3)."""
    obs, info = env.reset(seed=int(spec["seed"]), options={"episode": spec})
    frames, poses = [obs["rgb"]], [info["robot_pose"]]
    for t in range(upto):
        obs, _, _, _, info = env.step(np.asarray(actions[t], np.float64))
        frames.append(obs["rgb"])
        poses.append(info["robot_pose"])
    return frames, np.asarray(poses, np.float64)


def rank_state(policy, frames: list, actions: np.ndarray, t: int, pose, z_goal: torch.Tensor, target_field,
               scene, cam_cfg, rng: torch.Generator) -> dict:
    """One planning step t: K candidates from the proposer on the rebuilt history (frames 0..t, actions
    0..t-1), their imagined image cost, the same cost on the views rendered at their integrated poses,
    and the geodesic progress of their end poses toward the target."""
    from socialwm.kinematics import integrate_chunk
    from socialwm.planner.imagine import imagine_candidates
    from socialwm.planner.select import choose, image_cost, safety_cost

    hist_len = policy.history_len
    lo = max(0, t - hist_len + 1)
    dt, dev = policy.dtype, policy.device
    with torch.inference_mode():
        z_hist = policy.encode_images(frames[lo:t + 1])                                   # (Tc, M, D)
        a_ctx = torch.tensor(np.asarray(actions[lo:t], np.float32).reshape(-1, 3), dtype=dt, device=dev)
        a = np.asarray(actions[max(0, t - (hist_len - 1)):t], np.float32).reshape(-1, 3)
        pad = np.full((hist_len - 1 - len(a), 3), np.nan, np.float32)
        a_pad = torch.tensor(np.concatenate([pad, a]), dtype=dt, device=dev)
        chunks = policy.proposer.propose_batch([rng], z_hist[-1:], a_pad[None], policy.k, None)[0].to(dt)
        z_future = imagine_candidates(policy.wm, z_hist[None], a_ctx[None], chunks[None])[0]  # (K, H, M, D)
        imagined = image_cost(z_future, z_goal, policy.image_cost_kind).double().cpu().numpy()
        poses = integrate_chunk(chunks.double().cpu(), torch.as_tensor(np.asarray(pose, np.float64)))[:, 1:]
        k, h = poses.shape[:2]
        views = landscape.render_views(poses.reshape(-1, 3).numpy(), scene, cam_cfg, scene.family)
        z_true = policy.encode_images(views).view(k, h, *z_goal.shape)
        rendered = image_cost(z_true, z_goal, policy.image_cost_kind).double().cpu().numpy()
        c_safe = safety_cost(policy.wm, z_hist[-1], chunks, z_future, policy.safety_metric)
        cost = torch.as_tensor(imagined, dtype=c_safe.dtype, device=c_safe.device)
        index, admissible = choose(c_safe, cost, policy.tau, policy.fallback)
        fidelity = torch.nn.functional.cosine_similarity(z_future.flatten(2).float(), z_true.flatten(2).float(), dim=-1)
    d0 = target_field.distance(pose[:2])
    progress = np.array([d0 - target_field.distance(p[-1, :2].tolist()) for p in poses.numpy()])
    return {"step": int(t), "imagined": imagined.tolist(), "rendered": rendered.tolist(),
            "oracle_progress_m": progress.tolist(), "selected": index, "admissible": int(admissible.sum()),
            "imagined_true_cos": fidelity.mean(dim=0).cpu().tolist()}


def _best(state: dict, which: str) -> int:
    return int(np.argmax(state["oracle_progress_m"])) if which == "oracle" else int(np.argmin(state[which]))


def _scores(state: dict, which: str) -> np.ndarray:
    """Lower = better for every ranking (the oracle's progress negated)."""
    return -np.asarray(state["oracle_progress_m"]) if which == "oracle" else np.asarray(state[which])


def ranking_summary(states: list[dict], k: int, n_boot: int = 1000, seed: int = 0) -> dict:
    """Top-1 agreement of each pair of rankings (share of states whose best candidates coincide, with
    its 95% bootstrap interval over states; chance 1/K) and their mean Spearman rank correlation;
    selected_vs_oracle: the same for the candidate the planner would execute (its admissible choice,
    over the states with one); imagined_true_cos: per chunk step, the mean cosine similarity of the
    imagined latent to the rendered view's latent (the world model's fidelity in a static scene)."""
    out: dict = {"states": len(states), "K": int(k), "chance": 1.0 / max(k, 1)}
    if not states:
        return out
    for a, b in PAIRS:
        agree = [float(_best(s, a) == _best(s, b)) for s in states]
        rhos = [landscape.spearman(_scores(s, a), _scores(s, b)) for s in states]
        rhos = [r for r in rhos if r is not None]
        out[f"{a}_vs_{b}"] = {"top1": float(np.mean(agree)), "ci95": list(bootstrap_ci(agree, n_boot, seed)),
                              "spearman": float(np.mean(rhos)) if rhos else None}
    chosen = [float(s["selected"] == _best(s, "oracle")) for s in states if s.get("selected") is not None]
    if chosen:
        out["selected_vs_oracle"] = {"top1": float(np.mean(chosen)), "ci95": list(bootstrap_ci(chosen, n_boot, seed)),
                                     "states": len(chosen)}
    if all("imagined_true_cos" in s for s in states):
        out["imagined_true_cos"] = np.mean([s["imagined_true_cos"] for s in states], axis=0).tolist()
    return out


def rankings(policy, logs: list[Path], specs: dict, sim_cfg, goal: str, ev, spacing_m: float) -> dict:
    """Candidate rankings at `ev.diag_states` sampled steps of one goal setting's Social-WM logs."""
    from socialwm.eval.episodes import eval_sim_config
    from socialwm.eval.topomap import TopologicalMemory, render_goal_image, render_node_images
    from socialwm.sim.env import SocialNavEnv
    from socialwm.sim.geodesic import distance_field, get_grid
    from socialwm.sim.scene import scene_from_id

    env = SocialNavEnv(eval_sim_config(sim_cfg, "home"), mode="eval", render_obs=True)
    states, deviation = [], 0.0
    rng = torch.Generator().manual_seed(int(ev.seed))
    for path, steps in sample_states(logs, ev.diag_states, ev.seed).items():
        log = io.load_npz(path, "episode log")
        spec = specs[str(log["episode_id"])]
        frames, replayed = replay_frames(env, spec, log["actions"], max(steps))
        deviation = max(deviation, float(np.abs(replayed[:, :2] - log["robot"][:len(replayed), :2]).max()))
        scene = scene_from_id(str(log["scene"]))
        memory = TopologicalMemory.from_route(log["route"], spacing_m)
        grid = get_grid(scene, sim_cfg.robot.radius_m, sim_cfg.grid_res_m)
        subgoals = goal in SUBGOAL_GOALS
        images = render_node_images(memory, scene, sim_cfg.camera, scene.family) if subgoals else \
            render_goal_image(memory, scene, sim_cfg.camera, scene.family)[None]
        z_targets = policy.encode_images(images)
        fields = {}
        for t in steps:
            if subgoals:
                node = int(log["subgoal_index"][t]) if "subgoal_index" in log else len(memory) - 1
            else:
                node = 0
            target_xy = memory.node_poses[node, :2] if subgoals else np.asarray(log["goal"], np.float64)
            if node not in fields:
                fields[node] = distance_field(grid, target_xy)
            state = rank_state(policy, frames, log["actions"], t, log["robot"][t], z_targets[node], fields[node],
                               scene, sim_cfg.camera, rng)
            state.update(episode=path.stem, node=node if subgoals else -1)
            states.append(state)
    env.close()
    out = ranking_summary(states, policy.k, ev.diag_bootstrap, ev.seed)
    out.update(replay_max_deviation_m=deviation, per_state=states)
    return out


def run(setup, goals, tau: float | None, log=None) -> dict:
    """All three parts for the given image goal settings of stage 07; returns the diagnostics.json body."""
    from socialwm.eval.experiment import checkpoints, episodes_for, thresholds
    from socialwm.planner.social_wm import build_social_wm

    ev, sim = setup.eval, setup.sim
    th = thresholds(sim)
    out: dict = {"success_radius_m": th["success_radius_m"], "radii_m": list(ev.diag_radii_m), "approach": {},
                 "ranking": {}, "history": "replayed", "ranking_scene": "static (no pedestrians)"}
    dirs = {goal: setup.artifacts / "eval" / goal / "social_wm" for goal in goals}
    for goal, d in dirs.items():
        # the intervals of metrics.json: `aggregate`'s resampling (1000, seed 0), shared with SR
        out["approach"][goal] = {"social_wm": approach(d, th, ev.subgoal_spacing_m, ev.diag_radii_m)}
        plus = d.parent / "social_wm_plus"              # ours: the goal images placed on the map, when it ran
        if (plus / "episodes").is_dir():
            out["approach"][goal]["social_wm_plus"] = approach(plus, th, ev.subgoal_spacing_m, ev.diag_radii_m)
    if not (ev.diag_states or ev.diag_landscape_episodes or ev.diag_route_states):
        return out
    policy = build_social_wm(sim, setup.encoder, planner_cfg=setup.planner, tau=tau, jpeg_quality=setup.jpeg_quality,
                             **checkpoints(setup.artifacts))
    # the routes the landscape and the fixed chunks probe: the subgoal goal's logs when it ran
    source = next((d for g, d in dirs.items() if g in SUBGOAL_GOALS), next(iter(dirs.values())))
    if ev.diag_landscape_episodes:
        if log:
            log.info("diagnostics: cost landscape on %d episode(s)", ev.diag_landscape_episodes)
        out["landscape"] = landscapes(episode_logs(source), sim, space_encoders(policy), ev, ev.subgoal_spacing_m)
    if ev.diag_route_states:
        if log:
            log.info("diagnostics: fixed chunks at %d on-route state(s)", ev.diag_route_states)
        out["route_chunks"] = route_chunks.probe(policy, space_encoders(policy)["encoder"], world_models(setup, policy),
                                                 episode_logs(source), sim, ev.diag_route_states, ev.subgoal_spacing_m,
                                                 n_boot=ev.diag_bootstrap, seed=ev.seed)
    if ev.diag_states:
        for goal, d in dirs.items():
            specs = {s["episode_id"]: s for s in episodes_for(setup, "home", goal)}
            if log:
                log.info("diagnostics: candidate rankings at %d state(s) of %s", ev.diag_states, goal)
            out["ranking"][goal] = rankings(policy, episode_logs(d), specs, sim, goal, ev, ev.subgoal_spacing_m)
    return out


def world_models(setup, policy) -> dict:
    """The planner's world model ('social_wm') and every other stage-03 variant whose checkpoint exists."""
    from socialwm.wm.config import VARIANTS
    from socialwm.wm.model import load_world_model

    models = {"social_wm": policy.wm}
    for variant in VARIANTS:
        path = setup.artifacts / "train_wm" / variant / "model.pt"
        if variant not in models and path.is_file():
            models[variant] = load_world_model(path, map_location=policy.device).eval()
    return models


def write(path: Path, diag: dict) -> dict:
    """Write diagnostics.json, keeping the approach and ranking parts of goals this run did not replay
    (`make eval GOAL=...` replays one goal); returns what was written."""
    path = Path(path)
    if path.exists():
        old = io.read_json(path, "image diagnostics")
        for part in ("approach", "ranking"):
            diag[part] = {**old.get(part, {}), **diag.get(part, {})}
    io.write_json(path, diag)
    return diag
