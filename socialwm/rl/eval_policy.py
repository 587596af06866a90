"""A trained learned baseline as the evaluation runner's BatchPolicy (socialwm.eval.policy).

Per episode it keeps the observation builder (scan stack, previous action; socialwm.rl.env.ObsBuilder), NavThinker's
dynamics state, and an action sampler seeded by the episode's seed. Each step it takes the depth row of the
robot's camera (`DepthSensor`, ray cast from the scene's walls and the pedestrians' cylinders, as the env renders
its depth image) and builds the same observation vector as in training: depth, point goal, previous action.
Nothing else of `info` reaches the network (`observation` is the only input; tests/test_rl.py checks it).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from socialwm.rl.config import RLConfig
from socialwm.rl.env import ACTIONS, DepthSensor, ObsBuilder, action_table
from socialwm.rl.ppo import ROW_SPECS, build_models, split_current
from socialwm.sim.scene import scene_of_spec


@dataclass
class EpisodeState:
    walls: np.ndarray
    builder: ObsBuilder
    rng: np.random.Generator
    h: torch.Tensor | None = None
    z: torch.Tensor | None = None
    first: bool = True
    actions: list = field(default_factory=list)


def load_rl_checkpoint(path):
    """(row name, RLConfig, payload) of a stage-05 model.pt."""
    payload = torch.load(path, map_location="cpu", weights_only=False)
    return payload["row"], RLConfig(**payload["rl"]), payload


class RLPolicy:
    """name: the row; needs_rgb False (the depth row is ray cast without an image)."""

    needs_rgb = False

    def __init__(self, sim_cfg, checkpoint: str, name: str | None = None):

        row, cfg, payload = load_rl_checkpoint(checkpoint)
        if name is not None and name != row:
            raise ValueError(f"{checkpoint}: a '{row}' checkpoint, asked for '{name}'")
        if tuple(payload["actions"]) != ACTIONS:
            raise ValueError(f"{checkpoint}: actions {payload['actions']} differ from {ACTIONS}")
        self.name, self.cfg = row, cfg
        self.policy, _, self.dyn = build_models(ROW_SPECS[row], cfg)
        self.policy.load_state_dict(payload["policy"])
        self.policy.eval()
        if self.dyn is not None:
            self.dyn.load_state_dict(payload["dyn"])
            self.dyn.eval()
        self.sensor = DepthSensor(cfg, payload["hfov_deg"], sim_cfg.humans.radius_m)
        self.table = action_table(sim_cfg.robot)

    def start(self, ctx) -> EpisodeState:
        spec = ctx.spec
        walls = scene_of_spec(spec).walls
        state = EpisodeState(walls, ObsBuilder(self.cfg), np.random.default_rng([int(spec["seed"]), 5]))
        if self.dyn is not None:
            state.h, state.z = self.dyn.initial(1)
        return state

    def scan(self, state: EpisodeState, info: dict) -> np.ndarray:
        """The depth row at the robot's pose (the pedestrians are only where they occlude)."""
        return self.sensor.scan(state.walls, info["robot_pose"], info["humans"])

    def observation(self, state: EpisodeState, scan: np.ndarray, robot_pose, goal_xy) -> np.ndarray:
        """The network's input for this step: scan stack, point goal, previous action."""
        if not state.actions:
            state.builder.reset(scan)
        else:
            state.builder.push(scan, state.actions[-1])
        return state.builder.vector(robot_pose, goal_xy)

    @torch.no_grad()
    def act_batch(self, states: list, obs: list[dict], infos: list[dict]) -> list[np.ndarray]:
        vec = torch.from_numpy(np.stack([
            self.observation(s, self.scan(s, i), o["pose"], o["goal"]) for s, o, i in zip(states, obs, infos)]))
        extra = None
        if self.dyn is not None:
            scan, goal, prev = split_current(vec, self.cfg)
            h, z, _, _ = self.dyn.observe(torch.cat([s.h for s in states]), torch.cat([s.z for s in states]), prev,
                                          scan, goal, torch.tensor([s.first for s in states]))
            for j, s in enumerate(states):
                s.h, s.z, s.first = h[j:j + 1], z[j:j + 1], False
            extra = self.dyn.feature(h)
        logits = self.policy(vec, extra)[0]
        probs = torch.softmax(logits, dim=1).numpy().astype(np.float64)
        out = []
        for s, p in zip(states, probs):
            a = int(np.argmax(p)) if self.cfg.deterministic else int(s.rng.choice(len(p), p=p / p.sum()))
            s.actions.append(a)
            out.append(self.table[a].copy())
        return out

    def episode_log(self, state: EpisodeState) -> dict:
        return {"rl_action": np.asarray(state.actions, np.int8)}
