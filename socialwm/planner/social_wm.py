"""The Social-WM policy: encode -> propose -> imagine -> evaluate -> select, every step.

Per step (paper section 3.6): the RGB observation is encoded by the frozen encoder and the world
model's projector into z_t; the proposer draws K action chunks from the latent and action
history; all K are rolled through the world model in one batch; c_safe (mean ID residual of the
imagined transitions) decides admissibility (c_safe < tau); the admissible candidate with the
lowest task cost is chosen and its first action executed. Goal settings:

- final_position / position_subgoal: cost = min over the chunk of the distance from the
  kinematically integrated pose (odometry: obs["pose"]) to the goal / to the next memory node,
  Euclidean (the paper's) or geodesic on the scene map (`position_distance`);
- final_image / image_subgoal: cost = -max cosine similarity of the imagined latents to the goal
  image's latent / to the next node image's latent (the node by the robot's position).

The robot never sees human positions: only its camera, its pose and the goal.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Protocol

import cv2
import numpy as np
import torch

from socialwm.cvae.model import CVAEProposer, load_cvae
from socialwm.diffusion.model import DiffusionProposer, load_diffusion
from socialwm.eval.goals import BY_NAME as GOAL_SETTINGS
from socialwm.eval.policy import EpisodeContext
from socialwm.planner.cem import CEMProposer
from socialwm.planner.config import CEMConfig
from socialwm.planner.imagine import imagine_candidates
from socialwm.planner.select import choose, image_cost, position_cost, safety_cost


class Proposer(Protocol):
    """What proposes the K candidate chunks of a planning step (CVAE, Diffusion Policy, CEM)."""

    def reset(self) -> None:
        """A new episode."""

    def propose(self, z_hist: torch.Tensor, a_hist: torch.Tensor, k: int,
                score_fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """z_hist (Tc, M, D) latents, a_hist (Tc-1, 3) past actions [physical units] -> (k, H, 3) chunks
        [physical units]; score_fn: chunks (N, H, 3) -> (N,) task cost of their imagined futures, for
        a proposer that optimises it (CEM); the samplers ignore it."""


# name -> (world model, planner config, device, checkpoints / configs by keyword) -> Proposer
PROPOSERS: dict[str, Callable[..., Proposer]] = {
    "cvae": lambda wm, planner, device, src: CVAEProposer(
        load_cvae(src["cvae_path"], map_location=device), wm.cfg.history_len, planner.proposal_temperature,
        planner.proposal_include_mean),
    "cem": lambda wm, planner, device, src: CEMProposer.for_world_model(src["cem_cfg"] or CEMConfig(), wm),
    "diffusion": lambda wm, planner, device, src: DiffusionProposer(
        load_diffusion(src["diffusion_path"], map_location=device), wm.cfg.history_len),
}


class SocialWMPolicy:
    """Policy protocol (socialwm.eval.policy). wm: WorldModel; encoder: FrozenEncoder; proposer:
    a Proposer; tau: admissibility threshold (None = no safety check)."""

    needs_rgb = True

    def __init__(self, wm, encoder, proposer, candidates: int, tau: float | None, fallback: str = "wait",
                 jpeg_quality: int | None = 95, name: str = "social_wm", safety_metric: str = "xy",
                 position_distance: str = "euclidean"):
        if position_distance not in ("euclidean", "geodesic"):
            raise ValueError(f"position_distance must be 'euclidean' or 'geodesic', got {position_distance!r}")
        self.wm, self.encoder, self.proposer = wm.eval(), encoder, proposer
        self.safety_metric, self.position_distance = safety_metric, position_distance
        self.k, self.tau, self.fallback, self.name = candidates, tau, fallback, name
        self.jpeg_quality = jpeg_quality
        self.history_len = wm.cfg.history_len
        self.dtype = wm.predictor.head.weight.dtype
        self.device = wm.predictor.head.weight.device
        self.ctx = None

    # ---- latents -----------------------------------------------------------------------------
    def _jpeg(self, rgb: np.ndarray) -> np.ndarray:
        if self.jpeg_quality is None:
            return rgb
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        return cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1] if ok else rgb

    @torch.inference_mode()
    def encode_images(self, images) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> latents (B, M, D), as the cache + projector see them."""
        frames = np.stack([self._jpeg(im) for im in images])
        tokens = self.encoder(self.encoder.preprocess(frames)).to(torch.float16).float()  # the cache is fp16
        return self.wm.encode(tokens.to(self.dtype))

    # ---- Policy ------------------------------------------------------------------------------
    def reset(self, ctx: EpisodeContext) -> None:
        self.ctx = ctx
        self.proposer.reset()
        self.z_hist, self.a_hist = None, []
        self.z_goal_final = self.z_nodes = None
        if "final" in ctx.goal_images:
            self.z_goal_final = self.encode_images(ctx.goal_images["final"][None])[0]
        if "nodes" in ctx.goal_images:
            self.z_nodes = self.encode_images(ctx.goal_images["nodes"])
        self._fields = {}                      # geodesic distance fields by target (-1 = the goal)
        self._log = {k: [] for k in ("c_safe_selected", "n_admissible", "fallback", "subgoal_index")}
        self.last_plan = None

    def episode_log(self) -> dict:
        return {k: np.asarray(v, np.float32 if k == "c_safe_selected" else np.int32 if k != "fallback" else bool)
                for k, v in self._log.items()}

    def _task_cost(self, pose, chunks, z_future):
        goal, ctx = GOAL_SETTINGS[self.ctx.goal_setting], self.ctx
        node, target_xy = -1, ctx.goal_xy
        if goal.subgoals:
            node, target_xy = ctx.memory.subgoal(pose[:2])
        if goal.target == "position":
            return position_cost(pose, chunks, target_xy, self._field(node, target_xy)), node
        z_goal = self.z_nodes[node] if goal.subgoals else self.z_goal_final
        return image_cost(z_future, z_goal), node

    def _field(self, key: int, target_xy):
        """The geodesic distance field to a position target (None for the Euclidean cost)."""
        if self.position_distance == "euclidean":
            return None
        if key == -1 and self.ctx.goal_field is not None:
            return self.ctx.goal_field
        if self.ctx.nav_grid is None:
            raise ValueError("position_distance 'geodesic' needs the scene map (EpisodeContext.nav_grid)")
        if key not in self._fields:
            from socialwm.sim.geodesic import distance_field
            self._fields[key] = distance_field(self.ctx.nav_grid, np.asarray(target_xy, np.float64))
        return self._fields[key]

    @torch.inference_mode()
    def plan(self, obs: dict) -> dict:
        """One propose-imagine-evaluate-select cycle from an observation; returns the plan."""
        z_now = self.encode_images(obs["rgb"][None])[0]
        self.z_hist = z_now[None] if self.z_hist is None else torch.cat([self.z_hist, z_now[None]])[-self.history_len:]
        n_ctx = self.z_hist.shape[0]
        a_hist = torch.tensor(np.asarray(self.a_hist[len(self.a_hist) - (n_ctx - 1):], np.float32).reshape(-1, 3),
                              dtype=self.dtype, device=self.device)
        pose = np.asarray(obs["pose"], np.float64)

        def imagine(c: torch.Tensor) -> torch.Tensor:                                      # (N, H, M, D)
            return imagine_candidates(self.wm, self.z_hist, a_hist, c)

        chunks = self.proposer.propose(self.z_hist, a_hist, self.k, lambda c: self._task_cost(pose, c, imagine(c))[0])
        chunks = chunks.to(self.dtype)                                                        # (K, H, 3)
        z_future = imagine(chunks)                                                            # (K, H, M, D)
        c_safe = safety_cost(self.wm, z_now, chunks, z_future, self.safety_metric)
        cost, node = self._task_cost(pose, chunks, z_future)
        index, admissible = choose(c_safe, cost, self.tau, self.fallback)
        return {"chunks": chunks, "z_future": z_future, "c_safe": c_safe, "cost": cost, "index": index,
                "admissible": admissible, "node": node}

    def act(self, obs: dict, info: dict) -> np.ndarray:
        plan = self.last_plan = self.plan(obs)
        index = plan["index"]
        action = np.zeros(3) if index is None else plan["chunks"][index, 0].double().cpu().numpy()
        self.a_hist.append(action.astype(np.float32))
        self.a_hist = self.a_hist[-self.history_len:]
        self._log["c_safe_selected"].append(float(plan["c_safe"][index]) if index is not None else float("nan"))
        self._log["n_admissible"].append(int(plan["admissible"].sum()))
        self._log["fallback"].append(index is None or not bool(plan["admissible"][index]))
        self._log["subgoal_index"].append(int(plan["node"]))
        return action


def build_social_wm(sim_cfg, encoder_cfg, wm_path: str, cvae_path: str, planner_cfg, tau: float | None,
                    jpeg_quality: int = 95, name: str = "social_wm", safety: bool = True, proposer: str = "cvae",
                    cem_cfg=None, diffusion_path: str | None = None):
    """The Social-WM policy from its checkpoints (what the eval worker processes call).

    proposer: a name in PROPOSERS: 'cvae' (the default: the stage-04 CVAE), 'cem' (LeWM-style MPC with
    `cem_cfg`) or 'diffusion' (the Diffusion Policy checkpoint at `diffusion_path`): the planners ablation."""
    from socialwm.encoders.registry import make_encoder
    from socialwm.wm.model import load_world_model

    if proposer not in PROPOSERS:
        raise ValueError(f"proposer must be one of {', '.join(PROPOSERS)}, got {proposer!r}")
    device = planner_cfg.device
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    wm = load_world_model(wm_path, map_location=device)
    chunks = PROPOSERS[proposer](wm, planner_cfg, device, dict(cvae_path=cvae_path, cem_cfg=cem_cfg,
                                                               diffusion_path=diffusion_path))
    encoder = make_encoder(dataclasses.replace(encoder_cfg, device=device))
    return SocialWMPolicy(wm, encoder, chunks, planner_cfg.candidates, tau if safety else None, planner_cfg.fallback,
                          jpeg_quality if planner_cfg.jpeg_roundtrip else None, name=name,
                          safety_metric=planner_cfg.safety_metric, position_distance=planner_cfg.position_distance)
