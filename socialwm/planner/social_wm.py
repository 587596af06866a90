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
  image's latent / to the next node image's latent (the node by the robot's position); with a goal
  localiser (the social_wm_plus row, ours) the goal images are placed on the map at the episode's start
  (`socialwm.localiser.goal`) and the robot plans toward that position as toward a position goal.

The robot never sees human positions: only its camera, its pose and the goal.

Batched episodes (docs/method.md). `act_batch` steps B episodes in lockstep: their B frames go
through the encoder in one forward, the proposer draws for all B in one forward (CEM: one score
call per iteration), and the B x K candidates through the world model rollout and the residual in
one forward; each episode's history, subgoal tracking, selection and fallback are its own
(`EpisodeState`), and its random draws come from its own generator, seeded from the episode's seed.
`reset` / `act` are the B = 1 case.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np
import torch

from socialwm.cvae.model import CVAEProposer, load_cvae
from socialwm.diffusion.model import DiffusionProposer, load_diffusion
from socialwm.eval.goals import BY_NAME as GOAL_SETTINGS
from socialwm.eval.policy import EpisodeContext
from socialwm.io import jpeg_round_trip
from socialwm.planner.cem import CEMProposer
from socialwm.planner.config import CEMConfig
from socialwm.planner.give_way import (
    BLIND_AFTER_STEPS,
    BLIND_MARGIN_M,
    LOOKAHEAD_STEPS,
    STAND_M,
    give_way_action,
    in_view,
    pedestrian_near,
    with_edge_hypotheses,
)
from socialwm.planner.imagine import imagine_candidates
from socialwm.planner.recovery import BACKOFF, HOLD, Recovery
from socialwm.planner.select import choose, image_cost, position_cost, safety_cost


class Proposer(Protocol):
    """What proposes the K candidate chunks of a planning step (CVAE, Diffusion Policy, CEM).
    `start` / `propose_batch` serve B episodes in lockstep; `reset` / `propose` are one episode's."""

    def reset(self) -> None:
        """A new episode of `propose`."""

    def propose(self, z_hist: torch.Tensor, a_hist: torch.Tensor, k: int,
                score_fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """z_hist (Tc, M, D) latents, a_hist (Tc-1, 3) past actions [physical units] -> (k, H, 3) chunks
        [physical units]; score_fn: chunks (N, H, 3) -> (N,) task cost of their imagined futures, for
        a proposer that optimises it (CEM); the samplers ignore it."""

    def start(self, rng: torch.Generator) -> Any:
        """An episode's proposer state; its random draws come from `rng`."""

    def propose_batch(self, states: list, z_now: torch.Tensor, a_hist: torch.Tensor, k: int,
                      score_fn: Callable[[torch.Tensor], torch.Tensor]) -> torch.Tensor:
        """B episodes: z_now (B, M, D) current latents, a_hist (B, T-1, 3) past actions (NaN rows before
        the episode start) -> (B, k, H, 3); score_fn: chunks (B, N, H, 3) -> (B, N)."""


# name -> (world model, planner config, device, checkpoints / configs by keyword) -> Proposer
PROPOSERS: dict[str, Callable[..., Proposer]] = {
    "cvae": lambda wm, planner, device, src: CVAEProposer(
        load_cvae(src["cvae_path"], map_location=device), wm.cfg.history_len, planner.proposal_temperature,
        planner.proposal_include_mean),
    "cem": lambda wm, planner, device, src: CEMProposer.for_world_model(src["cem_cfg"] or CEMConfig(), wm),
    "diffusion": lambda wm, planner, device, src: DiffusionProposer(
        load_diffusion(src["diffusion_path"], map_location=device), wm.cfg.history_len),
}


@dataclass
class EpisodeState:
    """One episode of the Social-WM policy: ctx; rng: the generator of its random draws; proposal: the
    proposer's state; z_hist (Tc, M, D) latents of the last frames; a_hist: the actions issued since
    (float32 (3,), newest last); the goal latents; geodesic fields by target; the per-step log."""

    ctx: EpisodeContext
    rng: torch.Generator
    proposal: Any = None
    z_hist: torch.Tensor | None = None
    a_hist: list = field(default_factory=list)
    z_goal_final: torch.Tensor | None = None
    z_nodes: torch.Tensor | None = None
    fields: dict = field(default_factory=dict)         # geodesic distance fields by target (-1 = the goal)
    log: dict = field(default_factory=lambda: {k: [] for k in ("c_safe_selected", "n_admissible", "fallback",
                                                                   "subgoal_index")})
    last_plan: dict | None = None
    recovery: Any = None                                # socialwm.planner.recovery.RecoveryState (that row only)
    guard: Any = None                                   # socialwm.planner.depth_guard.GuardState (optional)
    step: int = 0
    target: str = "position"                            # what the task cost compares: 'position' or 'image'
    subgoals: bool = False                              # toward the memory's next node (else the final goal)
    goals: Any = None                                   # (k, 2) the goal localiser's places, best first (or None)
    goal_index: int = 0                                 # the one the robot heads for
    gave_way_step: int | None = None                    # the step the robot last gave way (socialwm.planner.give_way)


class SocialWMPolicy:
    """Policy protocol (socialwm.eval.policy). wm: WorldModel; encoder: FrozenEncoder; proposer:
    a Proposer; tau: admissibility threshold (None = no safety check)."""

    needs_rgb = True

    def __init__(self, wm, encoder, proposer, candidates: int, tau: float | None, fallback: str = "wait",
                 jpeg_quality: int | None = 95, name: str = "social_wm", safety_metric: str = "xy",
                 position_distance: str = "euclidean", image_cost_kind: str = "cosine_max", recovery_cfg=None,
                 robot_cfg=None, guard=None, localiser=None):
        if position_distance not in ("euclidean", "geodesic"):
            raise ValueError(f"position_distance must be 'euclidean' or 'geodesic', got {position_distance!r}")
        self.wm, self.encoder, self.proposer = wm.eval(), encoder, proposer
        self.safety_metric, self.position_distance = safety_metric, position_distance
        self.image_cost_kind = image_cost_kind
        self.k, self.tau, self.fallback, self.name = candidates, tau, fallback, name
        self.jpeg_quality = jpeg_quality
        self.history_len = wm.cfg.history_len
        self.dtype = wm.predictor.head.weight.dtype
        self.device = wm.predictor.head.weight.device
        # (B, Tc, M, D), (B, Tc-1, 3), (B, K, H, 3) -> (B, K, H, M, D); `use_rollout_runtime` swaps it
        self.rollout = lambda z, a, c: imagine_candidates(self.wm, z, a, c)
        self.state = None                      # the episode of reset / act
        # the social_wm_plus row (socialwm.planner.recovery): route and yield chunks, the detector, yield modes
        self.recovery = None
        if recovery_cfg is not None:
            if robot_cfg is None:
                raise ValueError("the recovery's route and yield chunks need the robot's config (robot_cfg)")
            self.recovery = Recovery(recovery_cfg, robot_cfg, wm.cfg.horizon_len)
        self.guard = guard                     # socialwm.planner.depth_guard.DepthGuard (social_wm_plus, optional)
        self._give_way_m = 0.0 if recovery_cfg is None else float(recovery_cfg.personal_space_m)
        if self._give_way_m > 0 and guard is None:
            raise ValueError("personal_space_m's give-way reads the depth camera's memory of pedestrians (guard)")
        self.localiser = localiser             # socialwm.localiser.goal.GoalLocaliser (social_wm_plus, image goals)

    def use_rollout_runtime(self, runtime: str) -> "SocialWMPolicy":
        """Run the candidates' rollout on 'torch' (eager) or 'openvino' (socialwm.planner.rollout_runtime)."""
        if runtime == "openvino":
            if self.device.type != "cpu":
                raise ValueError(f"planner.rollout_runtime=openvino runs on the CPU, not {self.device}")
            from socialwm.planner.rollout_runtime import OpenVINORollout

            self.rollout = OpenVINORollout(self.wm)
        elif runtime != "torch":
            raise ValueError(f"planner.rollout_runtime={runtime!r}: must be 'torch' or 'openvino'")
        return self

    # ---- latents -----------------------------------------------------------------------------
    def _jpeg(self, rgb: np.ndarray) -> np.ndarray:
        return rgb if self.jpeg_quality is None else jpeg_round_trip(rgb, self.jpeg_quality)

    @torch.inference_mode()
    def encode_images(self, images) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> latents (B, M, D), as the cache + projector see them."""
        frames = np.stack([self._jpeg(im) for im in images])
        tokens = self.encoder(self.encoder.preprocess(frames)).to(torch.float16).float()  # the cache is fp16
        return self.wm.encode(tokens.to(self.dtype))

    # ---- Policy ------------------------------------------------------------------------------
    def start(self, ctx: EpisodeContext) -> EpisodeState:
        """A new episode's state; its draws come from a generator seeded with the episode's seed."""
        rng = torch.Generator().manual_seed(int(ctx.spec.get("seed", 0)))
        goal = GOAL_SETTINGS[ctx.goal_setting]
        state = EpisodeState(ctx, rng, self.proposer.start(rng), target=goal.target, subgoals=goal.subgoals)
        if goal.target == "image" and self.localiser is not None:
            self._localise(state)
        if self.recovery is not None:
            if state.target != "position":
                raise ValueError(f"{self.name}: the recovery follows the geodesic distance to a position goal; "
                                 f"goal setting {ctx.goal_setting!r} has none (and no goal localiser places it)")
            state.recovery = self.recovery.start(state.ctx)      # a localised goal's route, not the reference one
            state.log.update(recovery_mode=[])
        if self.guard is not None:
            from socialwm.sim.scene import scene_of_spec

            state.guard = self.guard.start(scene_of_spec(ctx.spec).walls)
            state.log.update(guard_tracks=[], **({"guard_refused": []} if self.guard.refuse else {}))
        if self._give_way_m > 0:
            state.log.update(give_way=[])
        if state.target == "image" and "final" in ctx.goal_images:     # eq. 10's goal latents (not once localised)
            state.z_goal_final = self.encode_images(ctx.goal_images["final"][None])[0]
        if state.target == "image" and "nodes" in ctx.goal_images:
            state.z_nodes = self.encode_images(ctx.goal_images["nodes"])
        return state

    def _localise(self, state: EpisodeState) -> None:
        """Place the goal images on the map and plan toward the placed goal as toward a position goal (the
        episode's planning context gets that goal, its geodesic field and the field's path from the start as
        the route; no memory). Logs the placed goal and views."""
        from socialwm.sim.scene import scene_of_spec

        ctx = state.ctx
        if ctx.nav_grid is None:
            raise ValueError(f"{self.name}: the goal localiser needs the scene map (EpisodeContext.nav_grid)")
        jpeg = lambda images: np.stack([self._jpeg(im) for im in images])        # as the planner sees frames
        nodes = jpeg(ctx.goal_images["nodes"]) if "nodes" in ctx.goal_images else None
        start = np.asarray(ctx.spec["start"], np.float64)
        placed = self.localiser.locate(scene_of_spec(ctx.spec).walls, ctx.nav_grid, start,
                                       jpeg(ctx.goal_images["final"][None])[0], nodes)
        state.goals, state.target, state.subgoals = placed["goals"], "position", False
        self._head_for(state, 0, start)
        state.log.update(localised_goal=placed["goal_xy"].tolist(), localised_goals=placed["goals"].tolist(),
                         localised_views=placed["poses"].tolist(), localise_s=[placed["seconds"]], goal_hypothesis=[])

    def _head_for(self, state: EpisodeState, k: int, pose) -> None:
        """Plan toward the localiser's k-th goal place: the episode's planning context gets it as its goal,
        its geodesic field, and the field's path from `pose` as the route (no memory); the recovery restarts."""
        from socialwm.planner.recovery import field_path
        from socialwm.sim.geodesic import distance_field

        goal_xy = np.asarray(state.goals[k], np.float64)
        goal_field = distance_field(state.ctx.nav_grid, goal_xy)
        state.goal_index = k
        state.ctx = dataclasses.replace(state.ctx, goal_xy=goal_xy, memory=None, goal_field=goal_field,
                                        route=field_path(goal_field, np.asarray(pose, np.float64)[:2]))
        if self.recovery is not None and state.recovery is not None:
            state.recovery = self.recovery.start(state.ctx)

    def _search(self, state: EpisodeState, pose) -> None:
        """Arrived at the localiser's current goal place and the episode goes on: head for the next one."""
        if state.goals is None:
            return
        k = state.goal_index
        arrived = float(np.hypot(*(np.asarray(pose, np.float64)[:2] - state.ctx.goal_xy))) < self.localiser.cfg.arrive_m
        if arrived and k + 1 < len(state.goals):
            self._head_for(state, k + 1, pose)
        state.log["goal_hypothesis"].append(state.goal_index)

    def reset(self, ctx: EpisodeContext) -> None:
        self.state = self.start(ctx)

    def episode_log(self, state: EpisodeState | None = None) -> dict:
        log = (state or self.state).log
        floats = ("c_safe_selected", "localised_goal", "localised_goals", "localised_views", "localise_s")
        return {k: np.asarray(v, np.float32 if k in floats else np.int32 if k not in ("fallback", "give_way") else bool)
                for k, v in log.items()}

    def _task_cost(self, state: EpisodeState, pose, chunks, z_future):
        ctx = state.ctx
        node, target_xy = -1, ctx.goal_xy
        if state.subgoals:
            node, target_xy = ctx.memory.subgoal(pose[:2])
        rs = state.recovery
        if rs is not None and rs.mode == BACKOFF:
            return self.recovery.backoff_cost(rs, pose, chunks), node
        if rs is not None and rs.detour_at(state.step) is not None:                     # around the blocked passage
            return position_cost(pose, chunks, ctx.goal_xy, rs.detour), node
        if state.target == "position":
            return position_cost(pose, chunks, target_xy, self._field(state, node, target_xy)), node
        z_goal = state.z_nodes[node] if state.subgoals else state.z_goal_final
        return image_cost(z_future, z_goal, self.image_cost_kind), node

    def _field(self, state: EpisodeState, key: int, target_xy):
        """The geodesic distance field to a position target (None for the Euclidean cost)."""
        if self.position_distance == "euclidean":
            return None
        if key == -1 and state.ctx.goal_field is not None:
            return state.ctx.goal_field
        if state.ctx.nav_grid is None:
            raise ValueError("position_distance 'geodesic' needs the scene map (EpisodeContext.nav_grid)")
        if key not in state.fields:
            from socialwm.sim.geodesic import distance_field
            state.fields[key] = distance_field(state.ctx.nav_grid, np.asarray(target_xy, np.float64))
        return state.fields[key]

    @torch.inference_mode()
    def plan_batch(self, states: list[EpisodeState], obs: list[dict]) -> list[dict]:
        """One propose-imagine-evaluate-select cycle for B episodes from their observations; their plans."""
        z_now = self.encode_images([o["rgb"] for o in obs])                                  # (B, M, D)
        a_ctx, a_pad = [], []
        for s, z in zip(states, z_now):
            s.z_hist = z[None] if s.z_hist is None else torch.cat([s.z_hist, z[None]])[-self.history_len:]
            n_ctx = s.z_hist.shape[0]
            a = np.asarray(s.a_hist[len(s.a_hist) - (n_ctx - 1):], np.float32).reshape(-1, 3)
            a_ctx.append(torch.tensor(a, dtype=self.dtype, device=self.device))
            pad = np.full((self.history_len - 1 - len(a), 3), np.nan, np.float32)             # before the start
            a_pad.append(torch.tensor(np.concatenate([pad, a]), dtype=self.dtype, device=self.device))
        poses = [np.asarray(o["pose"], np.float64) for o in obs]
        groups: dict[int, list[int]] = {}                  # the rollout batches histories of one length
        for i, s in enumerate(states):
            groups.setdefault(s.z_hist.shape[0], []).append(i)

        def imagine(c: torch.Tensor) -> torch.Tensor:                                   # (B, N, H, M, D)
            out = [None] * len(states)
            for idx in groups.values():
                z = self.rollout(torch.stack([states[i].z_hist for i in idx]), torch.stack([a_ctx[i] for i in idx]),
                                 c[idx])
                for j, i in enumerate(idx):
                    out[i] = z[j]
            return torch.stack(out)

        def score(c: torch.Tensor) -> torch.Tensor:                                     # (B, N)
            z = imagine(c)
            return torch.stack([self._task_cost(s, p, c[i], z[i])[0] for i, (s, p) in enumerate(zip(states, poses))])

        chunks = self.proposer.propose_batch([s.proposal for s in states], z_now, torch.stack(a_pad), self.k, score)
        chunks = chunks.to(self.dtype)                                                       # (B, K, H, 3)
        k_proposed = chunks.shape[1]
        if self.recovery is not None and self.recovery.n_extra:                             # + route / yield chunks
            extra = torch.stack([self.recovery.extra_chunks(s.recovery, s.step, p, s.ctx.goal_xy)
                                 for s, p in zip(states, poses)])
            chunks = torch.cat([chunks, extra.to(chunks)], dim=1)
        k = chunks.shape[1]
        z_future = imagine(chunks)                                                           # (B, K, H, M, D)
        c_safe = safety_cost(self.wm, z_now.repeat_interleave(k, dim=0), chunks.flatten(0, 1),
                             z_future.flatten(0, 1), self.safety_metric).view(len(states), k)
        plans = []
        for i, (s, pose) in enumerate(zip(states, poses)):
            cost, node = self._task_cost(s, pose, chunks[i], z_future[i])
            c_choice = c_safe[i]
            if s.recovery is not None:                       # the extra chunks the current mode may take
                inf = torch.full_like(cost, float("inf"))
                selectable = self.recovery.selectable(s.recovery, k_proposed).to(cost.device)
                cost, c_choice = torch.where(selectable, cost, inf), torch.where(selectable, c_choice, inf)
            refused = None
            if s.guard is not None and self.guard.refuse:    # walking into a pedestrian the camera saw
                refused = self.guard.refused(s.guard, pose, chunks[i]).to(c_choice.device)
                c_choice = torch.where(refused, torch.full_like(c_choice, float("inf")), c_choice)
            index, admissible = choose(c_choice, cost, self.tau, self.fallback)
            plans.append({"chunks": chunks[i], "z_future": z_future[i], "c_safe": c_safe[i], "cost": cost,
                          "index": index, "admissible": admissible, "node": node, "refused": refused})
        return plans

    def plan(self, obs: dict) -> dict:
        """The plan of `reset`'s episode (`plan_batch` at B = 1)."""
        return self.plan_batch([self.state], [obs])[0]

    def _give_way(self, s: EpisodeState, pose, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """The action to take instead of `action` near the pedestrians the depth camera remembers
        (socialwm.planner.give_way): its translation dropped when it leaves the camera's view with one of them
        within personal_space_m + BLIND_MARGIN_M or soon after a give-way, and the give-way move when the robot
        would then stand with one within personal_space_m. Returns (action, whether it gives way)."""
        ped = with_edge_hypotheses(pose, self.guard.predicted(s.guard, LOOKAHEAD_STEPS),
                                   self.guard.edges(s.guard))
        recent = s.gave_way_step is not None and s.step - s.gave_way_step <= BLIND_AFTER_STEPS
        if not in_view(action, self.guard.hfov) and (
                recent or pedestrian_near(pose, ped, self._give_way_m + BLIND_MARGIN_M)):
            action = np.array([0.0, 0.0, action[2]])                     # no blind step beside people
        if float(np.hypot(action[0], action[1])) >= STAND_M:
            return action, False
        move = give_way_action(pose, ped, s.ctx.nav_grid, self.recovery.robot_cfg, LOOKAHEAD_STEPS,
                               self._give_way_m, self.guard.hfov, self.guard.distance_m)
        if move is None:
            return action, False
        s.gave_way_step = s.step
        return move, True

    def act_batch(self, states: list[EpisodeState], obs: list[dict], infos: list[dict]) -> list[np.ndarray]:
        """The nominal actions (fwd_m, lat_m, yaw_rad) of B episodes stepped together (infos: the depth
        guard's camera ray casts from their robot pose and pedestrians; unused without it)."""
        if self.guard is not None:
            for s, info in zip(states, infos):
                self.guard.sense(s.guard, s.step, info["robot_pose"], info["humans"])
        for s, o in zip(states, obs):
            self._search(s, o["pose"])
        actions = []
        for s, o, plan in zip(states, obs, self.plan_batch(states, obs)):
            s.last_plan, index = plan, plan["index"]
            rs = s.recovery
            hold = rs is not None and rs.mode == HOLD           # stand still: let whoever held the passage pass
            action = np.zeros(3) if index is None or hold else plan["chunks"][index, 0].double().cpu().numpy()
            if self._give_way_m > 0:                            # within a pedestrian's personal space
                action, gave_way = self._give_way(s, o["pose"], action)
                s.log["give_way"].append(gave_way)
            s.a_hist.append(action.astype(np.float32))
            s.a_hist = s.a_hist[-self.history_len:]
            s.log["c_safe_selected"].append(float(plan["c_safe"][index]) if index is not None else float("nan"))
            s.log["n_admissible"].append(int(plan["admissible"].sum()))
            s.log["fallback"].append(index is None or not bool(plan["admissible"][index]))
            s.log["subgoal_index"].append(int(plan["node"]))
            if s.guard is not None:
                if self.guard.refuse:
                    s.log["guard_refused"].append(int(plan["refused"].sum()))
                s.log["guard_tracks"].append(len(s.guard.tracks))
            if rs is not None:
                s.log["recovery_mode"].append(rs.mode)
                self.recovery.update(rs, s.step, o["pose"], s.ctx.goal_field)
            s.step += 1
            actions.append(action)
        return actions

    def act(self, obs: dict, info: dict) -> np.ndarray:
        return self.act_batch([self.state], [obs], [info])[0]


def build_social_wm(sim_cfg, encoder_cfg, wm_path: str, cvae_path: str, planner_cfg, tau: float | None,
                    jpeg_quality: int = 95, name: str = "social_wm", safety: bool = True, proposer: str = "cvae",
                    cem_cfg=None, diffusion_path: str | None = None, recovery_cfg=None,
                    localiser_path: str | None = None, localiser_cfg=None, subgoal_spacing_m: float = 1.0):
    """The Social-WM policy from its checkpoints (what the eval worker processes call).

    proposer: a name in PROPOSERS: 'cvae' (the default: the stage-04 CVAE), 'cem' (LeWM-style MPC with
    `cem_cfg`) or 'diffusion' (the Diffusion Policy checkpoint at `diffusion_path`): the planners ablation.
    recovery_cfg: a RecoveryConfig for the social_wm_plus row (socialwm.planner.recovery), None = the paper's.
    localiser_path: the stage-04 goal localiser (that row's image goals; None = eq. 10's image cost), matching and
    searching with localiser_cfg (a LocaliserConfig; None = the checkpoint's);
    subgoal_spacing_m: the topological memory's node spacing (the localiser walks its nodes)."""
    from socialwm.encoders.registry import make_encoder
    from socialwm.planner.depth_guard import DepthGuard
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
    guard = DepthGuard(recovery_cfg, sim_cfg) if recovery_cfg is not None and (
        recovery_cfg.depth_guard or recovery_cfg.personal_space_m > 0) else None
    localiser = None
    if localiser_path is not None:
        from socialwm.localiser.goal import GoalLocaliser
        from socialwm.localiser.model import load_depth_model

        localiser = GoalLocaliser(load_depth_model(localiser_path), sim_cfg.camera.hfov_deg, subgoal_spacing_m,
                                  localiser_cfg)
    policy = SocialWMPolicy(wm, encoder, chunks, planner_cfg.candidates, tau if safety else None, planner_cfg.fallback,
                            jpeg_quality if planner_cfg.jpeg_roundtrip else None, name=name,
                            safety_metric=planner_cfg.safety_metric, position_distance=planner_cfg.position_distance,
                            image_cost_kind=planner_cfg.image_cost, recovery_cfg=recovery_cfg, robot_cfg=sim_cfg.robot,
                            guard=guard, localiser=localiser)
    return policy.use_rollout_runtime(planner_cfg.rollout_runtime if device == "cpu" else "torch")
