"""One compact PPO (the structure of CleanRL's ppo.py, written for this project) shared by the three learned
baselines through hooks: the row's reward function (socialwm.rl.rewards), Falcon's auxiliary losses
(socialwm.rl.aux) and NavThinker's extra features from its dynamics model (socialwm.rl.dynamics).

Loop: n in-process envs (socialwm.rl.env.TrainEnv) step in lockstep for rl.rollout_steps; GAE(gamma, lambda)
with the episode boundary at termination and truncation alike, where a truncated episode (the step limit)
bootstraps: its last reward gains gamma x V(last observation), a terminated one (success, a human contact)
does not. Then rl.epochs passes over rl.minibatches minibatches: the clipped surrogate, the clipped value loss,
the entropy bonus, the auxiliary losses; advantages normalised per minibatch; Adam (eps 1e-5), gradient norm
clipped. NavThinker's model then trains on rl.dyn_batches replayed sequences.

Seeding: torch's global seed, a torch.Generator for action sampling, numpy generators for the envs and the
minibatches, all from train_rl.seed and the row; one thread: the same seed gives the same weights.
Every train_rl.checkpoint_every updates a checkpoint (weights, optimisers, curves, generators) is written; a
rerun resumes from it with fresh episodes.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from socialwm import io
from socialwm.config import to_dict
from socialwm.rl.config import RLConfig, TrainRLConfig
from socialwm.rl.env import ACTIONS, TrainEnv, obs_dim
from socialwm.rl.rewards import REWARDS
from socialwm.sim.config import SimConfig

LOG = logging.getLogger("socialwm.rl")


@dataclass(frozen=True)
class Row:
    """A learned baseline: its reward, whether it has Falcon's auxiliary heads, whether NavThinker's dynamics."""

    name: str
    aux: bool
    dynamics: bool

    @property
    def reward(self):
        return REWARDS[self.name]


ROW_SPECS = {"ppo_pointnav": Row("ppo_pointnav", False, False), "falcon": Row("falcon", True, False),
             "navthinker": Row("navthinker", True, True)}


def build_models(row: Row, cfg: RLConfig):
    """(policy, aux heads or None, dynamics model or None)."""
    from socialwm.rl.aux import FalconAux
    from socialwm.rl.dynamics import LatentDynamics
    from socialwm.rl.policy import ActorCritic

    return (ActorCritic(cfg, cfg.dyn_deter if row.dynamics else 0), FalconAux(cfg) if row.aux else None,
            LatentDynamics(cfg) if row.dynamics else None)


def _priv_batch(privs: list, n_h: int) -> dict:
    return {"count": np.array([p["count"] for p in privs], np.int64),
            "pos": np.stack([p["pos"] for p in privs]), "mask": np.stack([p["mask"] for p in privs]),
            "future": np.stack([p["future"] for p in privs])}


def split_current(obs: torch.Tensor, cfg: RLConfig):
    """(B, D) observation vectors -> the newest scan (B, R), the goal (B, 3), the previous action index + 1 (B,)."""
    kr = cfg.frame_stack * cfg.depth_rays
    return obs[:, kr - cfg.depth_rays:kr], obs[:, kr:kr + 3], obs[:, kr + 3].round().long()


def row_seed(seed: int, row: str) -> int:
    return int(np.random.SeedSequence([seed, list(ROW_SPECS).index(row)]).generate_state(1)[0])


class Trainer:
    """One row's training state (module docstring)."""

    def __init__(self, row: Row, cfg: RLConfig, sim_cfg: SimConfig, run: TrainRLConfig, scenes: int):
        self.row, self.cfg, self.sim_cfg, self.run, self.scenes = row, cfg, sim_cfg, run, scenes
        self.seed = row_seed(run.seed, row.name)
        torch.manual_seed(self.seed)
        self.policy, self.aux, self.dyn = build_models(row, cfg)
        params = list(self.policy.parameters()) + (list(self.aux.parameters()) if self.aux else [])
        self.opt = torch.optim.Adam(params, lr=cfg.lr, eps=1e-5)
        self.params = params
        self.dyn_opt = torch.optim.Adam(self.dyn.parameters(), lr=cfg.dyn_lr, eps=1e-5) if self.dyn else None
        self.gen = torch.Generator().manual_seed(self.seed)
        self.rng = np.random.default_rng(self.seed)
        self.update, self.global_step, self.history, self.train_s = 0, 0, [], 0.0
        self.replay = None
        if self.dyn:
            from socialwm.rl.dynamics import Replay
            self.replay = Replay(cfg, run.envs)

    @property
    def n_updates(self) -> int:
        per = self.cfg.rollout_steps * self.run.envs
        return max(1, -(-self.run.total_steps // per))

    # ---- checkpoints ---------------------------------------------------------------------------
    def state(self) -> dict:
        return {"policy": self.policy.state_dict(), "aux": self.aux.state_dict() if self.aux else None,
                "dyn": self.dyn.state_dict() if self.dyn else None, "opt": self.opt.state_dict(),
                "dyn_opt": self.dyn_opt.state_dict() if self.dyn_opt else None, "update": self.update,
                "global_step": self.global_step, "history": self.history, "train_s": self.train_s,
                "gen": self.gen.get_state(), "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(), "key": self.key(),
                "replay": None if self.replay is None else self.replay.state()}

    def load(self, st: dict) -> None:
        self.policy.load_state_dict(st["policy"])
        if self.aux:
            self.aux.load_state_dict(st["aux"])
        if self.dyn:
            self.dyn.load_state_dict(st["dyn"])
            self.dyn_opt.load_state_dict(st["dyn_opt"])
        self.opt.load_state_dict(st["opt"])
        self.update, self.global_step = st["update"], st["global_step"]
        self.history, self.train_s = st["history"], st["train_s"]
        self.gen.set_state(st["gen"])
        self.rng.bit_generator.state = st["rng"]
        torch.set_rng_state(st["torch_rng"])
        if self.replay is not None:
            self.replay.load(st["replay"])

    def key(self) -> dict:
        """What makes a checkpoint this run's: the row, the configs, the scenes."""
        run = {k: v for k, v in to_dict(self.run).items() if k not in ("workers", "progress", "rows")}
        return json.loads(json.dumps({"row": self.row.name, "rl": to_dict(self.cfg), "sim": to_dict(self.sim_cfg),
                                      "run": run, "scenes": self.scenes}, default=str))

    # ---- the loop ------------------------------------------------------------------------------
    def train(self, out_dir: Path, log=LOG) -> dict:
        cfg, run, row = self.cfg, self.run, self.row
        out_dir.mkdir(parents=True, exist_ok=True)
        ckpt = out_dir / "checkpoint.pt"
        if ckpt.is_file():
            st = torch.load(ckpt, weights_only=False)
            if st.get("key") == self.key():
                self.load(st)
                log.info("%s: resuming at update %d (%d steps)", row.name, self.update, self.global_step)
        start = self.update
        n, T = run.envs, cfg.rollout_steps
        replay = self.replay
        D = obs_dim(cfg)
        E = cfg.dyn_deter if self.dyn else 0
        obs_b = torch.zeros(T, n, D)
        extra_b = torch.zeros(T, n, E)
        act_b = torch.zeros(T, n, dtype=torch.long)
        logp_b, val_b, rew_b, done_b = (torch.zeros(T, n) for _ in range(4))
        priv_b = [None] * T
        t_start = time.perf_counter() - self.train_s
        truncated_run = False
        while self.update < self.n_updates:
            if run.max_train_minutes and time.perf_counter() - t_start > 60.0 * run.max_train_minutes:
                truncated_run = True
                break
            if self.update % run.checkpoint_every == 0 or self.update == start:
                # a segment between checkpoints starts fresh episodes from its own seed, so that a run resumed
                # from a checkpoint continues exactly as the uninterrupted run does
                env = TrainEnv(self.sim_cfg, cfg, n, self.scenes, seed=self.seed + 7919 * self.update,
                               need_privileged=row.aux or row.dynamics)
                obs = torch.from_numpy(env.obs)
                first = torch.ones(n, dtype=torch.bool)
                reward_prev = np.zeros(n, np.float32)
                h = z = None
                if self.dyn:
                    h, z = self.dyn.initial(n)
            finished, t_roll = [], time.perf_counter()
            for t in range(T):
                with torch.no_grad():
                    h, z, extra = self._observe(obs, h, z, first)
                    if extra is not None:
                        extra_b[t] = extra
                    logits, value, _ = self.policy(obs, extra)
                    probs = torch.softmax(logits, dim=1)
                    action = torch.multinomial(probs, 1, generator=self.gen).squeeze(1)
                    logp = torch.log(probs.gather(1, action[:, None]).squeeze(1) + 1e-12)
                if replay is not None:
                    scan, goal, prev = split_current(obs, cfg)
                    pb = _priv_batch(env.priv, cfg.aux_humans)
                    replay.add(scan=scan.numpy(), goal=goal.numpy(), prev=prev.numpy(), reward_prev=reward_prev,
                               first=first.numpy(), pos=pb["pos"], mask=pb["mask"], future=pb["future"])
                if row.aux:
                    priv_b[t] = _priv_batch(env.priv, cfg.aux_humans)
                obs_b[t], act_b[t], logp_b[t], val_b[t] = obs, action, logp, value
                next_obs, rewards, done, truncated, final_obs, fin = env.step(action.numpy(), row.reward)
                finished += fin
                for i, o in final_obs.items():      # bootstrap the truncated episodes on V(last observation)
                    with torch.no_grad():
                        ot = torch.from_numpy(o)[None]
                        hi, zi = (None, None) if h is None else (h[i:i + 1], z[i:i + 1])
                        ex = self._observe(ot, hi, zi, torch.zeros(1, dtype=torch.bool))[2]
                        rewards[i] += cfg.gamma * float(self.policy(ot, ex)[1])
                rew_b[t] = torch.from_numpy(rewards)
                done_b[t] = torch.from_numpy(done.astype(np.float32))
                reward_prev = np.where(done, 0.0, rewards).astype(np.float32)
                first = torch.from_numpy(done.copy())
                obs = torch.from_numpy(next_obs)
                self.global_step += n
            roll_s = time.perf_counter() - t_roll
            with torch.no_grad():
                next_value = self.policy(obs, self._observe(obs, h, z, first)[2])[1]
            adv = torch.zeros(T, n)
            last = torch.zeros(n)
            for t in reversed(range(T)):
                nv = next_value if t == T - 1 else val_b[t + 1]
                nonterm = 1.0 - done_b[t]
                delta = rew_b[t] + cfg.gamma * nv * nonterm - val_b[t]
                last = delta + cfg.gamma * cfg.gae_lambda * nonterm * last
                adv[t] = last
            ret = adv + val_b
            losses = self._update(obs_b, extra_b, act_b, logp_b, val_b, adv, ret, priv_b)
            if replay is not None and len(replay) >= max(cfg.dyn_warmup, cfg.dyn_seq):
                losses.update(self._train_dynamics(replay))
            self.update += 1
            self.train_s = time.perf_counter() - t_start
            rec = {"update": self.update, "env_steps": self.global_step, "episodes": len(finished),
                   "return": float(np.mean([f["return"] for f in finished])) if finished else None,
                   "SR": float(np.mean([f["success"] for f in finished])) if finished else None,
                   "H-Coll": float(np.mean([f["collision"] for f in finished])) if finished else None,
                   "timeout": float(np.mean([f["timeout"] for f in finished])) if finished else None,
                   "length": float(np.mean([f["length"] for f in finished])) if finished else None,
                   "steps_per_s": n * T / max(roll_s, 1e-9), "wall_s": round(self.train_s, 2), **losses}
            self.history.append(rec)
            if run.progress and self.update % run.progress == 0:
                recent = [r for r in self.history[-run.progress:] if r["SR"] is not None]
                log.info("%s: update %d/%d, %d steps, SR %.2f, H-Coll %.2f, return %.2f, %.0f steps/s", row.name,
                         self.update, self.n_updates, self.global_step,
                         np.mean([r["SR"] for r in recent]) if recent else float("nan"),
                         np.mean([r["H-Coll"] for r in recent]) if recent else float("nan"),
                         np.mean([r["return"] for r in recent]) if recent else float("nan"), rec["steps_per_s"])
            if self.update % run.checkpoint_every == 0:
                save_torch(ckpt, self.state())
        return {"complete": True, "truncated": truncated_run, "updates": self.update, "env_steps": self.global_step,
                "train_s": round(self.train_s, 2)}

    def _observe(self, obs: torch.Tensor, h, z, first: torch.Tensor):
        """NavThinker's dynamics model after observing obs from state (h, z): the new (h, z) and the detached
        feature the policy reads; (h, z, None) for the rows without one."""
        if not self.dyn:
            return h, z, None
        scan, goal, prev = split_current(obs, self.cfg)
        h, z, _, _ = self.dyn.observe(h, z, prev, scan, goal, first)
        return h, z, self.dyn.feature(h)

    def _update(self, obs_b, extra_b, act_b, logp_b, val_b, adv, ret, priv_b) -> dict:
        cfg = self.cfg
        T, n = act_b.shape
        B = T * n
        obs, extra = obs_b.reshape(B, -1), extra_b.reshape(B, -1)
        act, logp0, val0 = act_b.reshape(B), logp_b.reshape(B), val_b.reshape(B)
        adv, ret = adv.reshape(B), ret.reshape(B)
        targets = None
        if self.aux:
            targets = {k: torch.from_numpy(np.concatenate([p[k] for p in priv_b])) for k in priv_b[0]}
        mb = max(1, B // cfg.minibatches)
        stats = {"pg_loss": [], "v_loss": [], "entropy": [], "approx_kl": []}
        aux_stats: dict[str, list] = {}
        for _ in range(cfg.epochs):
            perm = torch.from_numpy(self.rng.permutation(B))
            for s in range(0, B, mb):
                idx = perm[s:s + mb]
                logits, value, feat = self.policy(obs[idx], extra[idx] if self.dyn else None)
                logprobs = torch.log_softmax(logits, dim=1)
                new_logp = logprobs.gather(1, act[idx][:, None]).squeeze(1)
                entropy = -(logprobs.exp() * logprobs).sum(1).mean()
                ratio = (new_logp - logp0[idx]).exp()
                a = adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8) if len(idx) > 1 else a
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
                v_clip = val0[idx] + (value - val0[idx]).clamp(-cfg.clip, cfg.clip)
                v_loss = 0.5 * torch.max((value - ret[idx]) ** 2, (v_clip - ret[idx]) ** 2).mean()
                loss = pg + cfg.value_coef * v_loss - cfg.entropy_coef * entropy
                if self.aux:
                    aux_loss, parts = self.aux.loss(feat, {k: v[idx] for k, v in targets.items()})
                    loss = loss + aux_loss
                    for k, v in parts.items():
                        aux_stats.setdefault(k, []).append(v)
                self.opt.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    stats["approx_kl"].append(float(((ratio - 1) - (new_logp - logp0[idx])).mean()))
                stats["pg_loss"].append(pg.item())
                stats["v_loss"].append(v_loss.item())
                stats["entropy"].append(entropy.item())
        return {k: float(np.mean(v)) for k, v in {**stats, **aux_stats}.items()}

    def _train_dynamics(self, replay) -> dict:
        cfg, out = self.cfg, {}
        for _ in range(cfg.dyn_batches):
            batch = replay.sample(self.rng, cfg.dyn_batch, cfg.dyn_seq)
            loss, parts = self.dyn.loss(batch, self.gen)
            self.dyn_opt.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.dyn.parameters(), 100.0)
            self.dyn_opt.step()
            for k, v in parts.items():
                out.setdefault(k, []).append(v)
        return {k: float(np.mean(v)) for k, v in out.items()}

    def model_payload(self) -> dict:
        """model.pt: what the evaluation needs to rebuild the policy (socialwm.rl.eval_policy)."""
        return {"row": self.row.name, "rl": to_dict(self.cfg), "actions": list(ACTIONS),
                "hfov_deg": self.sim_cfg.camera.hfov_deg, "human_radius_m": self.sim_cfg.humans.radius_m,
                "policy": self.policy.state_dict(), "dyn": self.dyn.state_dict() if self.dyn else None,
                "env_steps": self.global_step, "key": self.key()}


def save_torch(path: Path, obj) -> None:
    with io.atomic_path(path) as tmp:
        torch.save(obj, tmp)


def train_row(name: str, cfg: RLConfig, sim_cfg: SimConfig, run: TrainRLConfig, scenes: int, out_dir: Path,
              log=LOG) -> dict:
    """Train one row into out_dir/{model.pt, history.json, summary.json} (resuming from checkpoint.pt); a row
    whose summary.json carries this run's key is kept as it is."""
    torch.set_num_threads(run.num_threads)
    out_dir = Path(out_dir)
    trainer = Trainer(ROW_SPECS[name], cfg, sim_cfg, run, scenes)
    summary_path = out_dir / "summary.json"
    if summary_path.is_file() and (out_dir / "model.pt").is_file():
        old = io.read_json(summary_path, "train_rl row summary")
        if old.get("key") == trainer.key():
            log.info("%s: up to date (%d steps)", name, old["env_steps"])
            return old
    result = trainer.train(out_dir, log)
    save_torch(out_dir / "model.pt", trainer.model_payload())
    io.write_json(out_dir / "history.json", trainer.history)
    tail = [r for r in trainer.history[-max(1, len(trainer.history) // 10):] if r["SR"] is not None]
    summary = {**result, "row": name, "key": trainer.key(), "envs": run.envs, "total_steps": run.total_steps,
               "final_SR": float(np.mean([r["SR"] for r in tail])) if tail else None,
               "final_H-Coll": float(np.mean([r["H-Coll"] for r in tail])) if tail else None,
               "final_return": float(np.mean([r["return"] for r in tail])) if tail else None,
               "parameters": sum(p.numel() for p in trainer.policy.parameters())}
    io.write_json(summary_path, summary)
    (out_dir / "checkpoint.pt").unlink(missing_ok=True)
    return summary
