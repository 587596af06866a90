"""`make bench`: speed benchmarks, written to reports/<profile>/bench.md (docs/benchmarks.md).

Every figure is a median over repeated runs on this machine, in one process with one thread
per library, so that "per core" means what it says.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from socialwm import io  # noqa: E402
from socialwm.config import load_params  # noqa: E402
from socialwm.pipeline import machine_description  # noqa: E402
from socialwm.report.figures import md_table  # noqa: E402

PAPER_TRANSITIONS = 463_645
PAPER_EPISODES = 11_676
PAPER_PLANNING_MS = 51          # CVAE planning step on an NVIDIA A5000 (paper section "Efficiency and Latency")


def bench_sim(sim_cfg, size: int, steps: int, repeats: int, collect_cfg=None) -> dict:
    """Env steps per second with rendering at size x size (collect mode, behaviour policy).

    With `collect_cfg`, times the real collection loop (policy + step + JPEG) instead."""
    from socialwm.baselines.route_follower import RouteFollower
    from socialwm.collect import BehaviourPolicy, run_episode
    from socialwm.sim.env import SocialNavEnv

    cfg = dataclasses.replace(sim_cfg, camera=dataclasses.replace(sim_cfg.camera, width=size, height=size),
                              humans=dataclasses.replace(sim_cfg.humans, min_count=sim_cfg.humans.max_count))
    env = SocialNavEnv(cfg, mode="collect")
    rates = []
    for r in range(repeats):
        n, seed = 0, 1000 * r
        if collect_cfg is not None:
            policy = BehaviourPolicy(cfg.robot, collect_cfg, np.random.default_rng(r))
            t0 = time.perf_counter()
            while n < steps:
                ep = run_episode(env, policy, seed, seed % 8, collect_cfg.max_steps, collect_cfg.jpeg_quality)
                n += len(ep["nominal"]) + 1
                seed += 1
        else:
            follower = RouteFollower(cfg.robot)
            _, info = env.reset(seed=seed, options={"scene_index": 0})
            t0 = time.perf_counter()
            while n < steps:
                _, _, term, trunc, info = env.step(follower.act(info))
                n += 1
                if term or trunc:
                    seed += 1
                    follower.reset()
                    _, info = env.reset(seed=seed, options={"scene_index": seed % 8})
        rates.append(n / (time.perf_counter() - t0))
    env.close()
    return dict(size=size, steps_per_s=statistics.median(rates), runs=repeats, humans=cfg.humans.max_count)


def _warm(cores, scenes: int) -> None:
    """One episode start in every scene for every core, untimed, the pedestrians' ORCA simulators for every
    human count, and every scene's anchor-to-anchor pedestrian routes: each core's per-scene state (its robot's
    physics space, one ORCA obstacle tree per human count) and the scenes' route caches are then built, as they
    are after the first minute of stage 05, and the timed steps measure the steady state rather than one-time
    set-up (16 lockstep cores would pay theirs 16 times within a round of a few hundred steps each)."""
    from socialwm.sim.humans import warm_anchor_routes

    built = {}
    for core in cores:
        for s in range(scenes):
            core.reset(np.random.default_rng(s), scene_index=s)
            core.warm_crowds()
            built[core.scene.scene_id] = (core.scene, core.cfg.grid_res_m)
    for scene, res_m in built.values():
        warm_anchor_routes(scene, res_m)


def _discrete_pursuit(follower, info, yaw_max: float) -> int:
    """The route follower's command as one of the Discrete(4) actions: turn while the heading error is large,
    else forward (stop when it would not move)."""
    fwd, _, yaw = follower.act(info)
    if abs(yaw) > 0.5 * yaw_max:
        return 2 if yaw > 0 else 3
    return 1 if fwd > 0.02 else 0


RL_BLOCK_STEPS = 96     # env steps each env of a round plays before the next env's turn (6 lockstep steps of 16)


def bench_rl_env(sim_cfg, rl_cfg, steps: int, repeats: int, size: int = 128, lockstep: int = 16,
                 block: int = RL_BLOCK_STEPS) -> dict:
    """Steps/s on one core of the learned baselines' training env (depth row, no image; socialwm.rl.env.TrainEnv,
    one env, max humans) with the point-nav reward and with Falcon's (privileged targets included), against the
    RGB env at size x size (SocialNavEnv, mode 'eval'), on the same two Discrete(4) action streams: `pursuit`
    (the route follower's commands as discrete actions: episodes as a navigating policy plays them, which end at
    the goal within a few dozen steps, so episode starts weigh more) and `random` (uniform: episodes that end on a
    contact or at the step limit, so mostly steps); median of `repeats` rounds, with the episode starts per 1,000
    steps each env had (`{stream}_{env}_starts_per_1k`). Only the envs' own calls are timed (step and episode
    starts; the training env's reward and privileged targets are inside its step), not the route follower that
    picks the pursuit actions.

    The training env is timed twice: one env, and `lockstep` envs stepped together as stage 05 trains them
    (train_rl.envs; one ray cast serves them all), as env steps per second in total. In a round the five envs of
    a stream are all built and warmed first (`_warm`: one untimed episode start per scene and core, and every
    scene's anchor-to-anchor routes), then take turns of `block` env steps until each has played `steps`, so
    that a change in the machine's speed during a round (a shared virtual machine's, say) reaches every env
    alike and the ratios keep only the envs' own difference."""
    from socialwm.rl.env import TrainEnv, action_table, training_sim_config
    from socialwm.rl.rewards import falcon, habitat

    cfg = dataclasses.replace(sim_cfg, humans=dataclasses.replace(sim_cfg.humans, min_count=sim_cfg.humans.max_count))
    rgb_cfg = training_sim_config(dataclasses.replace(cfg, camera=dataclasses.replace(cfg.camera, width=size,
                                                                                      height=size)), 8)
    table, yaw_max = action_table(cfg.robot), cfg.robot.yaw_max_rad
    envs = ("rgb", "ppo_pointnav", "falcon", "ppo_pointnav_lockstep", "falcon_lockstep")
    rates = {(stream, env): [] for stream in ("pursuit", "random") for env in envs}
    starts = {key: [] for key in rates}
    for r in range(repeats):
        for stream in ("pursuit", "random"):
            runs = {"rgb": _RGBEnvRun(rgb_cfg, table, yaw_max, stream, steps, r)}
            for row, fn in (("ppo_pointnav", habitat), ("falcon", falcon)):
                for n in (1, lockstep):
                    train_env = TrainEnv(cfg, rl_cfg, n, 8, seed=r, need_privileged=row == "falcon")
                    _warm(train_env.cores, 8)
                    train_env.reset_all()
                    runs[row if n == 1 else f"{row}_lockstep"] = _TrainEnvRun(train_env, fn, stream, steps, r, yaw_max)
            _take_turns(list(runs.values()), block)
            for key, run in runs.items():
                rates[(stream, key)].append(run.rate)
                starts[(stream, key)].append(run.starts_per_1k)
    med = {k: statistics.median(v) for k, v in rates.items()}
    return dict(size=size, rays=rl_cfg.depth_rays, runs=repeats, humans=cfg.humans.max_count, steps=steps,
                lockstep=lockstep, block=block,
                **{f"{s}_{e}_steps_per_s": v for (s, e), v in med.items()},
                **{f"{s}_{e}_starts_per_1k": statistics.median(v) for (s, e), v in starts.items()},
                **{f"{s}_ratio_{e}": med[(s, e)] / med[(s, "rgb")] for (s, e) in med if e != "rgb"})


def _take_turns(runs: list, block: int) -> None:
    """Advance the runs by `block` env steps each in turn (the first to go rotating every turn) until all are done."""
    turn = 0
    while not all(run.done for run in runs):
        for k in range(len(runs)):
            runs[(turn + k) % len(runs)].advance(block)
        turn += 1


class _EnvRun:
    """A timed run of `calls` calls of `n` env steps each (a lockstep step of n envs, or one env's step), played
    `advance` env steps at a time; busy: seconds in the env's own calls, ends: episodes that ended."""

    def __init__(self, n: int, calls: int):
        self.n, self.calls = n, calls
        self.k, self.busy, self.ends = 0, 0.0, 0

    @property
    def done(self) -> bool:
        return self.k >= self.calls

    @property
    def rate(self) -> float:
        """Env steps per second (all n envs together)."""
        return self.k * self.n / self.busy

    @property
    def starts_per_1k(self) -> float:
        return 1000.0 * self.ends / (self.k * self.n)


class _RGBEnvRun(_EnvRun):
    """`steps` env steps of the RGB env (SocialNavEnv, eval mode) on one action stream, timing the env's own calls
    (step and episode starts)."""

    def __init__(self, cfg, table, yaw_max: float, stream: str, steps: int, seed: int):
        from socialwm.baselines.route_follower import RouteFollower
        from socialwm.sim.env import SocialNavEnv

        super().__init__(1, steps)
        self.table, self.yaw_max, self.stream = table, yaw_max, stream
        self.rand = np.random.default_rng(seed).integers(0, 4, size=steps).tolist()
        self.follower, self.rng = RouteFollower(cfg.robot), np.random.default_rng(seed)
        self.env = SocialNavEnv(cfg, mode="eval")
        _warm([self.env.core], 8)
        _, self.info = self.env.reset(seed=seed, options={"scene_index": int(self.rng.integers(8))})

    def advance(self, m: int) -> None:
        env, table, rng = self.env, self.table, self.rng
        for _ in range(min(m, self.calls - self.k)):
            a = _discrete_pursuit(self.follower, self.info, self.yaw_max) if self.stream == "pursuit" \
                else self.rand[self.k]
            t0 = time.perf_counter()
            _, _, term, trunc, self.info = env.step(table[a])
            if term or trunc:
                _, self.info = env.reset(options={"scene_index": int(rng.integers(8))})
            self.busy += time.perf_counter() - t0
            if term or trunc:
                self.follower.reset()
                self.ends += 1
            self.k += 1


class _TrainEnvRun(_EnvRun):
    """About `steps` env steps (all of `env`'s envs together: steps // n lockstep steps) of one action stream,
    timing env.step only (not the route followers that pick the pursuit actions)."""

    def __init__(self, env, reward_fn, stream: str, steps: int, seed: int, yaw_max: float):
        from socialwm.baselines.route_follower import RouteFollower

        super().__init__(env.n, max(1, steps // env.n))
        self.env, self.reward_fn, self.stream, self.yaw_max = env, reward_fn, stream, yaw_max
        self.followers = [RouteFollower(env.sim_cfg.robot) for _ in range(env.n)]
        self.rand = np.random.default_rng(seed).integers(0, 4, size=(self.calls, env.n))

    def advance(self, m: int) -> None:
        env = self.env
        for _ in range(min(max(1, round(m / env.n)), self.calls - self.k)):
            if self.stream == "pursuit":
                a = np.array([_discrete_pursuit(f, {"robot_pose": c.physics.pose, "route": c.route, "goal": c.goal},
                                                self.yaw_max) for f, c in zip(self.followers, env.cores)])
            else:
                a = self.rand[self.k]
            t0 = time.perf_counter()
            done = env.step(a, self.reward_fn)[2]
            self.busy += time.perf_counter() - t0
            for i in np.flatnonzero(done).tolist():
                self.followers[i].reset()
                self.ends += 1
            self.k += 1


def rl_env_section(r: dict) -> list[str]:
    def starts(stream, env):                          # episode starts per 1,000 steps (older bench.json: none)
        v = r.get(f"{stream}_{env}_starts_per_1k")
        return "-" if v is None else f"{v:.1f}"

    rows = []
    for stream, what in (("pursuit", "route pursuit"), ("random", "uniform random")):
        rows += [[what, f"RGB env {r['size']}x{r['size']}", f"{r[f'{stream}_rgb_steps_per_s']:.1f}", "1.00",
                  starts(stream, "rgb")],
                 [what, "training env, point-nav reward", f"{r[f'{stream}_ppo_pointnav_steps_per_s']:.1f}",
                  f"{r[f'{stream}_ratio_ppo_pointnav']:.2f}", starts(stream, "ppo_pointnav")],
                 [what, "training env, Falcon reward + privileged targets", f"{r[f'{stream}_falcon_steps_per_s']:.1f}",
                  f"{r[f'{stream}_ratio_falcon']:.2f}", starts(stream, "falcon")]]
        if f"{stream}_ppo_pointnav_lockstep_steps_per_s" in r:
            rows += [[what, f"training env x {r['lockstep']} in lockstep (as stage 05), {name}",
                      f"{r[f'{stream}_{row}_lockstep_steps_per_s']:.1f}", f"{r[f'{stream}_ratio_{row}_lockstep']:.2f}",
                      starts(stream, f"{row}_lockstep")]
                     for row, name in (("ppo_pointnav", "point-nav reward"),
                                       ("falcon", "Falcon reward + privileged targets"))]
    return [f"## Learned baselines' training env (depth row of {r['rays']} rays, no image; {r['humans']} humans)", "",
            f"One env, and {r.get('lockstep', 1)} stepped together as stage 05 trains them (env steps/s in total), "
            f"on one core against the RGB env at {r['size']}x{r['size']} (eval mode) on the same Discrete(4) action "
            "streams: route pursuit (the route follower's commands as discrete actions: its episodes end at the goal "
            "within a few dozen steps, so episode starts weigh more) and uniform random (its episodes end on a "
            "contact or at the step limit: mostly steps; the last column counts each env's episode starts); "
            f"{r['steps']} steps, "
            + (f"the envs taking turns of {r['block']} env steps, " if "block" in r else "interleaved, ")
            + f"median of {r['runs']} rounds, "
            "timing the envs' own calls (steps and episode starts, not the route follower picking the actions), "
            "every env warmed first (one untimed episode start per scene, the pedestrians' ORCA simulators for every "
            "pedestrian count, and the scenes' anchor-to-anchor pedestrian routes: its robot physics, ORCA obstacle "
            "trees and route cache built, as in a long training run); "
            "goal: at least 3x the RGB env.", "",
            md_table(["actions", "env", "steps/s (one core)", "ratio to RGB", "episode starts / 1,000 steps"], rows),
            ""]


def bench_encoders(enc_cfg, sizes: list[int]) -> list[dict]:
    import torch

    from socialwm.encode_cache import bench_encoder

    torch.set_num_threads(os.cpu_count() or 1)  # encoding uses every core, as stage 02 does
    out = []
    for size in sizes:
        res = bench_encoder(dataclasses.replace(enc_cfg, image_size=size), image_size=size, batch=64)
        out.append(dict(size=size, **res))
    return out


def bench_encoder_runtimes(enc_cfg, image_size: int = 128, batches=(1, 64), threads: int = 2,
                           repeats: int = 7) -> list[dict]:
    """images/s of preprocess + encode per CPU runtime (torch eager, openvino) on the same weights at
    image_size, `threads` intra-op threads, interleaved in one process (median of `repeats` rounds,
    each timing >= 32 images per batch size), with each row's ratio to torch eager at its batch."""
    import torch

    from socialwm.encoders.registry import make_encoder

    torch.set_num_threads(threads)
    frames = np.random.default_rng(0).integers(0, 256, (max(batches), image_size, image_size, 3), dtype=np.uint8)
    encoders = {rt: make_encoder(dataclasses.replace(enc_cfg, image_size=image_size, device="cpu", runtime=rt))
                for rt in ("torch", "openvino")}
    rates = {(rt, b): [] for rt in encoders for b in batches}
    with torch.inference_mode():
        for _ in range(repeats):
            for rt, enc in encoders.items():
                for b in batches:
                    calls = max(1, 32 // b)
                    time.sleep(0.05)                     # the other runtime's threads stop spinning
                    enc.features(enc.preprocess(frames[:b]))
                    t0 = time.perf_counter()
                    for _ in range(calls):
                        enc.features(enc.preprocess(frames[:b]))
                    rates[(rt, b)].append(b * calls / (time.perf_counter() - t0))
    torch.set_num_threads(1)
    return [dict(runtime=rt, image_size=image_size, batch=b, threads=threads, runs=repeats,
                 images_per_s=statistics.median(rates[(rt, b)]),
                 ratio_to_torch=statistics.median(rates[(rt, b)]) / statistics.median(rates[("torch", b)]))
            for rt, b in rates]


def encoder_runtimes_section(rows: list[dict]) -> list[str]:
    r0 = rows[0]
    return [f"## Frozen encoder per CPU runtime ({r0['image_size']} px, {r0['threads']} threads)", "",
            f"Same weights, preprocess + encode, interleaved in this process, median of {r0['runs']} rounds.", "",
            md_table(["runtime", "batch", "images/s", "ratio to torch eager"],
                     [[r["runtime"], r["batch"], f"{r['images_per_s']:.1f}", f"{r['ratio_to_torch']:.2f}"]
                      for r in rows]), ""]


RUNTIME_NAMES = {"torch": "torch eager", "openvino": "OpenVINO"}


def planner_variants(params, artifacts_root: Path) -> dict[str, dict]:
    """The proposers to time, as the paper's planners table names them: CVAE always, with the params'
    `planner.rollout_runtime`, and beside it the CVAE on the other runtime (`CVAE, rollout on OpenVINO` when
    the params' is torch and OpenVINO is installed, `CVAE, rollout on torch eager` when it is openvino); MPC
    (CEM with the `ablations.cem` settings); Diffusion Policy once stage 08 has trained it. A variant's
    `planner` entry changes the params' planner section."""
    variants = {"CVAE": {}}
    runtime = params["planner"].rollout_runtime
    if runtime == "torch" and importlib.util.find_spec("openvino") is not None:
        variants["CVAE, rollout on OpenVINO"] = dict(planner=dict(rollout_runtime="openvino"))
    elif runtime == "openvino":
        variants["CVAE, rollout on torch eager"] = dict(planner=dict(rollout_runtime="torch"))
    variants["MPC"] = dict(proposer="cem", cem_cfg=params["ablations"].cem)
    diffusion = artifacts_root / "ablations" / "diffusion" / "model.pt"
    if diffusion.is_file():
        variants["Diffusion Policy"] = dict(proposer="diffusion", diffusion_path=str(diffusion))
    return variants


def bench_planner(params, artifacts_root: Path, steps: int, repeats: int) -> dict | None:
    """Per-step latency of the Social-WM planner (encode + propose K + imagine + evaluate + select)
    from the trained checkpoints, in closed loop on the first fixed test episodes, at 1 thread and
    at every core, for each proposer of `planner_variants`. None when stages 03 / 04 have not run."""
    import torch

    from socialwm.eval.episodes import eval_sim_config, make_episode_set
    from socialwm.eval.runner import episode_context
    from socialwm.planner.social_wm import build_social_wm
    from socialwm.report.paper import paper_numbers
    from socialwm.sim.env import SocialNavEnv

    wm_path = artifacts_root / "train_wm" / "social_wm" / "model.pt"
    cvae_path = artifacts_root / "train_cvae" / "model.pt"
    if not (wm_path.is_file() and cvae_path.is_file()):
        return None
    calib = artifacts_root / "eval" / "planner_calibration.json"
    tau = io.read_json(calib, "planner calibration")["tau"] if calib.exists() else 1.0
    sim = eval_sim_config(params["sim"], "home")
    env = SocialNavEnv(sim, mode="eval")
    episodes = make_episode_set(params["sim"], "home", 4, params["eval"].seed)["episodes"]
    spacing = params["eval"].subgoal_spacing_m
    rows = []
    for name, variant in planner_variants(params, artifacts_root).items():
        variant = dict(variant)
        planner_cfg = dataclasses.replace(params["planner"], **variant.pop("planner", {}))
        policy = build_social_wm(sim, params["encoder"], str(wm_path), str(cvae_path), planner_cfg, tau,
                                 params["collect"].jpeg_quality, **variant)
        for threads in sorted({1, os.cpu_count() or 1}):
            torch.set_num_threads(threads)
            totals, encodes = [], []
            for r in range(repeats):
                spec = episodes[r % len(episodes)]
                obs, info = env.reset(seed=int(spec["seed"]), options={"episode": spec})
                policy.reset(episode_context(env, info, spec, "final_position", spacing))
                lat = []
                for i in range(steps + 5):
                    t0 = time.perf_counter()
                    action = policy.act(obs, info)
                    if i >= 5:                                   # the first steps warm the allocator up
                        lat.append(1000 * (time.perf_counter() - t0))
                    obs, _, term, trunc, info = env.step(action)
                    if term or trunc:
                        obs, info = env.reset(seed=int(spec["seed"]), options={"episode": spec})
                        policy.reset(episode_context(env, info, spec, "final_position", spacing))
                t0 = time.perf_counter()
                for _ in range(20):
                    policy.encode_images(obs["rgb"][None])
                encodes.append(1000 * (time.perf_counter() - t0) / 20)
                totals.append(lat)
            medians = [statistics.median(x) for x in totals]
            rows.append(dict(planner=name, threads=threads, median_ms=statistics.median(medians),
                             p95_ms=float(np.percentile(np.concatenate(totals), 95)),
                             encode_ms=statistics.median(encodes), runs=repeats, steps=steps,
                             candidates=params["planner"].candidates, horizon=policy.wm.cfg.horizon_len))
    env.close()
    torch.set_num_threads(1)
    paper = paper_numbers()["efficiency"]
    return {"rows": rows, "goal_ms": PAPER_PLANNING_MS, "paper_ms": paper["latency_ms"],
            "paper_device": paper["device"], "rollout_runtime": params["planner"].rollout_runtime}


def planner_section(planner: dict) -> list[str]:
    r0 = planner["rows"][0]
    paper = planner.get("paper_ms", {"CVAE": planner["goal_ms"]})
    device = planner.get("paper_device", "A5000 GPU")
    runtime = planner.get("rollout_runtime", "torch")
    return [f"## Social-WM planning step (K={r0['candidates']}, H={r0['horizon']}, encoding included)", "",
            "Closed loop on the first fixed test episodes, `final_position`, timing `policy.act` "
            f"(median of {r0['runs']} runs of {r0['steps']} steps; the p95 pools every step). "
            f"The goal for CVAE is the paper's {planner['goal_ms']} ms; the paper's column is on {device}. "
            f"The world-model rollout runs on {RUNTIME_NAMES.get(runtime, runtime)} (`planner.rollout_runtime`) "
            "unless a row names another runtime.", "",
            md_table(["planner", "torch threads", "median [ms]", "p95 [ms]", "of which encoding [ms]", "paper [ms]"],
                     [[r.get("planner", "CVAE"), r["threads"], f"{r['median_ms']:.1f}", f"{r['p95_ms']:.1f}",
                       f"{r['encode_ms']:.1f}", paper.get(r.get("planner", "CVAE"), "-")]
                      for r in planner["rows"]]), ""]


def bench_closed_loop(params, artifacts_root: Path, batch: int, repeats: int, max_steps: int = 50,
                      goal: str = "image_subgoal") -> dict:
    """Closed-loop throughput [episode-steps/s] of Social-WM (CVAE) in one process at the eval workers'
    torch threads: the per-episode runner (B = 1) against the lockstep one (B = `batch`), alternating,
    median of `repeats`; each run plays the first 2 x batch fixed test episodes of `goal`, capped at
    `max_steps` steps (episode starts included). {"skipped": why} without stages 03 / 04's checkpoints."""
    import torch

    from socialwm.eval.episodes import eval_sim_config, make_episode_set
    from socialwm.eval.runner import MethodSpec, build_policy, run_episodes
    from socialwm.sim.env import SocialNavEnv

    wm_path = artifacts_root / "train_wm" / "social_wm" / "model.pt"
    cvae_path = artifacts_root / "train_cvae" / "model.pt"
    if not (wm_path.is_file() and cvae_path.is_file()):
        return {"skipped": f"no trained checkpoints under {artifacts_root} (stages 03 / 04); run `make all "
                           f"PROFILE=...` first, or `make bench PROFILE=test` after `make all PROFILE=test`"}
    calib = artifacts_root / "eval" / "planner_calibration.json"
    tau = io.read_json(calib, "planner calibration")["tau"] if calib.exists() else 1.0
    sim = eval_sim_config(params["sim"], "home")
    cap = min(max_steps, sim.episode.max_steps)
    sim = dataclasses.replace(sim, episode=dataclasses.replace(sim.episode, max_steps=cap))
    episodes = make_episode_set(params["sim"], "home", 2 * batch, params["eval"].seed)["episodes"]
    threads = max(params["planner"].num_threads, 1)
    torch.set_num_threads(threads)
    policy = build_policy(MethodSpec("social_wm", dict(
        encoder_cfg=params["encoder"], planner_cfg=params["planner"], tau=tau,
        jpeg_quality=params["collect"].jpeg_quality, wm_path=str(wm_path), cvae_path=str(cvae_path))), sim)
    envs = [SocialNavEnv(sim, mode="eval") for _ in range(batch)]
    spacing = params["eval"].subgoal_spacing_m
    rates: dict[int, list[float]] = {1: [], batch: []}
    for _ in range(repeats):
        for b in (1, batch):
            t0, steps = time.perf_counter(), 0
            for _, log in run_episodes(envs[:b], policy, episodes, goal, spacing):
                steps += len(log["actions"])
            rates[b].append(steps / (time.perf_counter() - t0))
    for env in envs:
        env.close()
    torch.set_num_threads(1)
    one, many = statistics.median(rates[1]), statistics.median(rates[batch])
    return dict(method="social_wm (CVAE)", goal=goal, batch_episodes=batch, episodes=len(episodes),
                max_steps=sim.episode.max_steps, torch_threads=threads, runs=repeats,
                per_episode_steps_per_s=one, batched_steps_per_s=many, batched_ratio=many / one)


def closed_loop_section(closed: dict) -> list[str]:
    if "skipped" in closed:
        return ["## Closed-loop throughput", "", f"Skipped: {closed['skipped']}.", ""]
    c = closed
    return ["## Closed-loop throughput (Social-WM, CVAE proposer)", "",
            f"Episode-steps per second of one evaluation process ({c['torch_threads']} torch thread(s)), "
            f"`{c['goal']}`, the first {c['episodes']} fixed test episodes capped at {c['max_steps']} steps "
            f"(episode starts included), median of {c['runs']} alternating runs. The per-episode runner steps one "
            f"episode at a time (`eval.batch_episodes: 1`); the batched one steps {c['batch_episodes']} in lockstep, "
            "one encoder / proposer / world-model forward for all of them. Goal: batched >= 4x.", "",
            md_table(["runner", "episodes in lockstep", "episode-steps/s", "ratio"],
                     [["per-episode", 1, f"{c['per_episode_steps_per_s']:.1f}", "1.00"],
                      ["batched", c["batch_episodes"], f"{c['batched_steps_per_s']:.1f}",
                       f"{c['batched_ratio']:.2f}"]]),
            ""]


class _Progress:
    """One line on stderr as each benchmark section starts: its number, name and the minutes so far (the full
    bench runs about a quarter of an hour on 2 cores, and writes bench.md at the end)."""

    def __init__(self, sections: int):
        self.t0, self.k, self.n = time.perf_counter(), 0, sections

    def __call__(self, what: str) -> None:
        self.k += 1
        print(f"bench [{self.k}/{self.n}] {what} ({(time.perf_counter() - self.t0) / 60:.1f} min so far)",
              file=sys.stderr, flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description="Social-WM benchmarks")
    parser.add_argument("--profile", default="default")
    parser.add_argument("--params", default="params.yaml")
    parser.add_argument("--artifacts", default="artifacts")
    parser.add_argument("--reports", default="reports")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="few steps (smoke test of the benchmark itself)")
    parser.add_argument("--batch", type=int, default=0,
                        help="episodes in lockstep for the closed-loop throughput (0 = eval.batch_episodes, or 8 if 1)")
    parser.add_argument("--planner-only", action="store_true",
                        help="only the planning-step latency -> reports/<profile>/bench_planner.{md,json}")
    args = parser.parse_args(argv)
    if args.quick:
        args.steps, args.repeats = 60, 1
    params = load_params(args.params, args.profile)
    if args.planner_only:
        planner = bench_planner(params, Path(args.artifacts) / args.profile, 40 if args.quick else 200, args.repeats)
        if planner is None:
            raise SystemExit("error: no trained checkpoints; run stages 03 and 04 first (make train_cvae)")
        lines = [f"# Planning-step latency (profile `{args.profile}`)", "", f"Machine: {machine_description()}.", ""]
        lines += planner_section(planner)
        out = Path(args.reports) / args.profile / "bench_planner.md"
        io.write_text(out, "\n".join(lines))
        io.write_json(out.with_suffix(".json"), dict(planner=planner, machine=machine_description()))
        print("\n".join(lines))
        return
    sim_cfg, collect_cfg = params["sim"], params["collect"]
    default_size = sim_cfg.camera.width
    sizes = sorted({default_size, 128, 224})
    cores = os.cpu_count() or 1

    progress = _Progress(7)
    progress(f"simulator at {', '.join(f'{s}x{s}' for s in sizes)}")
    sim_rows = [bench_sim(sim_cfg, s, args.steps, args.repeats) for s in sizes]
    progress("collection loop at 224x224")
    coll_224 = bench_sim(sim_cfg, 224, args.steps, args.repeats, collect_cfg=collect_cfg)
    progress("learned baselines' training env against the RGB env")
    rl_env = bench_rl_env(sim_cfg, params["rl"], args.steps, args.repeats, lockstep=params["train_rl"].envs)
    projected_h = PAPER_TRANSITIONS / (coll_224["steps_per_s"] * min(cores, 2)) / 3600

    enc_rows = []
    progress("frozen encoder")
    try:
        enc_rows = bench_encoders(dataclasses.replace(params["encoder"], name="efficientnet_lite0"),
                                  sorted({params["encoder"].image_size, 224}))
    except ImportError as err:  # encoders not in this checkout
        print(f"skipping encoder benchmark: {err}")

    progress("frozen encoder per CPU runtime")
    runtime_rows = bench_encoder_runtimes(dataclasses.replace(params["encoder"], name="efficientnet_lite0"),
                                          repeats=args.repeats)
    goals = {128: 800, 224: 250}
    lines = [f"# Benchmarks (profile `{args.profile}`)", "",
             f"Machine: {machine_description()}. Medians over {args.repeats} runs of {args.steps} steps, "
             "one process, one thread per library.", "",
             "## Simulator (env.step with rendering, max humans, route-follower actions)", "",
             md_table(["resolution", "steps/s (one core)", "goal"],
                      [[f"{r['size']}x{r['size']}", f"{r['steps_per_s']:.1f}", goals.get(r["size"], "-")]
                       for r in sim_rows]), "",
             f"Collection loop at 224x224 (behaviour policy + step + JPEG): "
             f"{coll_224['steps_per_s']:.1f} steps/s per core. Projected time to collect the paper-scale "
             f"dataset ({PAPER_EPISODES} episodes, {PAPER_TRANSITIONS} transitions) on 2 cores: "
             f"**{projected_h:.2f} h**.", ""]
    lines += rl_env_section(rl_env)
    if enc_rows:
        lines += [f"## Frozen encoder (efficientnet_lite0, runtime {params['encoder'].runtime}, {cores} threads)", "",
                  md_table(["input", "images/s at batch 64", "latency at batch 1 [ms]"],
                           [[f"{r['size']}x{r['size']}", f"{r.get('images_per_s', float('nan')):.1f}",
                             f"{r.get('latency_ms', float('nan')):.2f}"] for r in enc_rows]), ""]
        stats_path = Path(args.artifacts) / args.profile / "collect" / "stats.json"
        own = [r for r in enc_rows if r["size"] == params["encoder"].image_size]
        if stats_path.exists() and own:
            stats = io.read_json(stats_path, "collect stats")
            frames = stats["transitions"] + stats["episodes"]
            minutes = frames / own[0]["images_per_s"] / 60
            lines += [f"Encoding this profile's {frames} collected frames at {own[0]['size']}x{own[0]['size']} "
                      f"takes about **{minutes:.1f} min** at that rate (goal for the default profile: at most 10).", ""]
    lines += encoder_runtimes_section(runtime_rows)
    progress("planning step")
    planner = bench_planner(params, Path(args.artifacts) / args.profile, 40 if args.quick else 200,
                            args.repeats)
    if planner:
        lines += planner_section(planner)
    else:
        lines += ["## Social-WM planning step", "", "Skipped: run stages 03 and 04 first (make train_cvae).", ""]
    batch = args.batch or (params["eval"].batch_episodes if params["eval"].batch_episodes > 1 else 8)
    progress(f"closed-loop throughput, 1 and {batch} episodes in lockstep")
    closed_loop = bench_closed_loop(params, Path(args.artifacts) / args.profile, batch, 1 if args.quick else 3,
                                    20 if args.quick else 50)
    lines += closed_loop_section(closed_loop)
    out = Path(args.reports) / args.profile / "bench.md"
    io.write_text(out, "\n".join(lines))
    io.write_json(out.with_suffix(".json"), dict(sim=sim_rows, collect_224=coll_224, rl_env=rl_env,
                                                 projected_paper_collect_h=projected_h, encoders=enc_rows,
                                                 encoder_runtimes=runtime_rows, planner=planner,
                                                 closed_loop=closed_loop, machine=machine_description()))
    print("\n".join(lines))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
