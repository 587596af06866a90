"""Fixed chunks on the route: does the world model's imagination rank actions as the true views do?

A controlled companion of the candidate ranking at logged states (`socialwm.eval.diagnostics`), for the
image goals' cost (docs/metrics.md). The states are ideal ones: the robot stands on the reference route
`ahead_m` of arc length before a topological-memory node, facing along the route, with a history of T
frames `step_m` apart behind it on the same straight segment (moving forward, as the behaviour
data does); the node's image is the goal. Every state scores the same fixed chunks (`chunks`: standing,
forward at half and full speed, backing off, side steps, turns, forward turns; each action held for the
H steps) twice with the planner's image cost: on each world model's imagined latents, and on the views
truly rendered at the chunk's kinematically integrated poses (a static scene: no pedestrians, as node
images are). Forward along the route is the move that brings the node into view; a world model whose
imagination ranks like the true views agrees with them on the best chunk (top-1 agreement; chance
1 / number of chunks).

The world models compared are the planner's (`social_wm`) and any other stage-03 variant given, each
through its own projector; the frozen encoder's tokens are shared.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.metrics import bootstrap_ci


def chunks(robot_cfg, horizon: int) -> dict[str, np.ndarray]:
    """name -> (H, 3) chunk [physical units]: each action held for H steps, from the robot's bounds."""
    f, b, lat, yaw = robot_cfg.fwd_max_m, robot_cfg.fwd_min_m, robot_cfg.lat_max_m, robot_cfg.yaw_max_rad
    actions = {"stand": (0, 0, 0), "forward_half": (f / 2, 0, 0), "forward": (f, 0, 0), "back": (b, 0, 0),
               "step_left": (0, lat, 0), "step_right": (0, -lat, 0), "turn_left_half": (0, 0, yaw / 2),
               "turn_right_half": (0, 0, -yaw / 2), "turn_left": (0, 0, yaw), "turn_right": (0, 0, -yaw),
               "forward_left": (f, 0, yaw / 2), "forward_right": (f, 0, -yaw / 2)}
    return {k: np.tile(np.asarray(v, np.float64), (horizon, 1)) for k, v in actions.items()}


def route_states(route: np.ndarray, node_arcs: np.ndarray, ahead_m: float, history: int, step_m: float) -> list:
    """[(node index, (T, 3) history poses, oldest first)] for the nodes k >= 1 whose history (T poses
    `step_m` apart ending `ahead_m` before the node) lies on one straight route segment."""
    route = np.asarray(route, np.float64)
    seg = np.diff(route, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = length > 1e-9
    start, seg, length = route[:-1][keep], seg[keep], length[keep]
    cum = np.concatenate([[0.0], np.cumsum(length)])
    out = []
    for k in range(1, len(node_arcs)):
        s_now = float(node_arcs[k]) - ahead_m
        s_old = s_now - step_m * (history - 1)
        if s_old < 0:
            continue
        i = int(np.searchsorted(cum, s_now, side="right") - 1)
        i = min(max(i, 0), len(seg) - 1)
        if s_old < cum[i] - 1e-9:                     # the history would turn a corner
            continue
        yaw = math.atan2(seg[i, 1], seg[i, 0])
        arcs = s_old + step_m * np.arange(history)
        xy = start[i] + ((arcs - cum[i]) / length[i])[:, None] * seg[i]
        out.append((k, np.column_stack([xy, np.full(history, yaw)])))
    return out


def probe(policy, tokens, models: dict, logs: list[Path], sim_cfg, n_states: int, spacing_m: float,
          ahead_m: float = 1.0, step_m: float = 0.2, n_boot: int = 1000, seed: int = 0) -> dict:
    """Up to n_states on-route states along the routes of `logs` (in order), with tokens: images (B, H, W, 3)
    uint8 -> the frozen encoder's tokens as the planner sees them (`diagnostics.space_encoders`' 'encoder'):
    per world model in `models` (name -> WorldModel), the top-1 agreement of its imagined ranking of the
    fixed chunks with the true views' ranking in its latent space (95% bootstrap interval over states),
    and for both rankings how often each chunk ranks first and each chunk's mean image cost."""
    from socialwm.eval.landscape import render_views
    from socialwm.eval.topomap import TopologicalMemory, render_node_images
    from socialwm.kinematics import integrate_chunk
    from socialwm.planner.imagine import imagine_candidates
    from socialwm.planner.select import image_cost
    from socialwm.sim.scene import scene_from_id

    history = policy.history_len
    kinds = chunks(sim_cfg.robot, policy.wm.cfg.horizon_len)
    names = list(kinds)
    c = torch.tensor(np.stack([kinds[n] for n in names]), dtype=torch.float32)            # (C, H, 3)
    a_hist = torch.tensor([[step_m, 0.0, 0.0]] * (history - 1), dtype=torch.float32)      # the history's steps
    imagined, truth = {m: [] for m in models}, {m: [] for m in models}
    n_done = 0
    for path in logs:
        if n_done >= n_states:
            break
        log = io.load_npz(path, "episode log", keys=("route", "scene"))
        scene = scene_from_id(str(log["scene"]))
        memory = TopologicalMemory.from_route(log["route"], spacing_m)
        states = route_states(log["route"], memory.arc_m, ahead_m, history, step_m)[:n_states - n_done]
        if not states:
            continue
        goal_tokens = tokens(render_node_images(memory, scene, sim_cfg.camera, scene.family))
        n_done += len(states)
        for node, poses in states:
            hist_tokens = tokens(render_views(poses, scene, sim_cfg.camera, scene.family))
            ends = integrate_chunk(c.double(), torch.as_tensor(poses[-1]))[:, 1:]            # (C, H, 3)
            views = render_views(ends.reshape(-1, 3).numpy(), scene, sim_cfg.camera, scene.family)
            view_tokens = tokens(views)
            for name, wm in models.items():
                dt = wm.predictor.head.weight.dtype
                with torch.inference_mode():
                    z_goal = wm.encode(goal_tokens[node:node + 1].to(dt))[0]
                    z_hist = wm.encode(hist_tokens.to(dt))
                    z_fut = imagine_candidates(wm, z_hist[None], a_hist[None].to(dt), c[None].to(dt))[0]
                    imagined[name].append(image_cost(z_fut, z_goal, policy.image_cost_kind).double().numpy())
                    z_true = wm.encode(view_tokens.to(dt)).view(*z_fut.shape)
                    truth[name].append(image_cost(z_true, z_goal, policy.image_cost_kind).double().numpy())
    as_array = lambda d: {m: np.asarray(v).reshape(-1, len(names)) for m, v in d.items()}  # noqa: E731
    return summarize(names, as_array(truth), as_array(imagined), n_boot, seed,
                     how=f"the robot {ahead_m} m of route before a node facing along it, T={history} frames "
                         f"{step_m} m apart behind it on one straight segment; goal: the node's image; "
                         f"cost: planner.image_cost '{policy.image_cost_kind}'; true: the views rendered "
                         f"along each chunk (static scene), in each model's latent space")


def summarize(names: list[str], truth: dict[str, np.ndarray], imagined: dict[str, np.ndarray], n_boot: int = 1000,
              seed: int = 0, how: str = "") -> dict:
    """Costs (S, C) of the C chunks at S states (lower = better) per model: `truth` on the rendered views,
    `imagined` on the model's rollouts; each model's imagined best chunk against its own true best."""
    out: dict = {"chunks": names, "chance": 1.0 / max(len(names), 1), "how": how, "models": {},
                 "states": int(len(next(iter(imagined.values()), [])))}
    for name, cost in imagined.items():
        true_cost = truth[name]
        agree = (cost.argmin(axis=1) == true_cost.argmin(axis=1)).astype(float).tolist() if len(cost) else []
        out["models"][name] = {"imagined": _ranked(cost, names), "true": _ranked(true_cost, names),
                               "top1_vs_true": float(np.mean(agree)) if agree else None,
                               "ci95": list(bootstrap_ci(agree, n_boot, seed)) if agree else None}
    return out


def _ranked(cost: np.ndarray, names: list[str]) -> dict:
    if len(cost) == 0:
        return {"best_share": {}, "mean_cost": {}}
    share = np.bincount(cost.argmin(axis=1), minlength=len(names)) / len(cost)
    return {"best_share": {n: float(s) for n, s in zip(names, share)},
            "mean_cost": {n: float(v) for n, v in zip(names, cost.mean(axis=0))}}
