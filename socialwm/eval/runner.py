"""One episode runner for every method (docs/metrics.md, docs/artifacts.md).

`evaluate` plays a fixed list of test episodes with one method and one goal setting, in parallel
over processes (each builds its policy and `batch_episodes` envs once); each process steps
`batch_episodes` episodes in lockstep (`run_episodes`: one `act_batch` call per step for all of
them, so Social-WM batches its encoder and world model across episodes), and an episode that ends
is replaced by the next of the process's list. It writes

    <out_dir>/episodes/<episode_id>.npz   robot (T+1,3), humans (T+1,N,2), actions (T,3) nominal,
                                          realized (T,3), wall_contact (T,), latency_ms (T,), goal (2,),
                                          scene, geodesic_length_m, run_hash, + the method's own logs
    <out_dir>/episodes.csv                the per-episode metrics recomputed from those logs
    <out_dir>/metrics.json                docs/artifacts.md: rates, ci95, latency_ms {median, p95}

Logs are written atomically one episode at a time; a rerun with the same `run_hash` keeps the
episodes already played (an interrupted evaluation resumes), a different hash replays them.
With batch_episodes = 1 the processes take one episode at a time from a shared queue; with B > 1
each takes a fixed share (every n-th of the list), so a rerun batches the same episodes together
and gives identical logs. latency_ms is the lockstep step's wall time divided by its episodes.
metrics.json is always recomputed from the npz logs with `socialwm.metrics`, so the logs are
enough to check every number.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing as mp
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from socialwm import io
from socialwm.errors import ArtifactError
from socialwm.eval.goals import GOALS, IMAGE_GOALS, SUBGOAL_GOALS
from socialwm.eval.policy import EpisodeContext, PerEpisode
from socialwm.metrics import aggregate, metrics_from_npz


@dataclass(frozen=True)
class MethodSpec:
    """A method by name plus the picklable arguments its builder takes (configs, checkpoint paths)."""

    name: str
    kwargs: dict = field(default_factory=dict)


def build_policy(method: MethodSpec, sim_cfg):
    """The BatchPolicy of a method (socialwm.eval.policy; the one registry of evaluated methods)."""
    if method.name == "astar":
        from socialwm.baselines.astar import AStarPolicy
        return PerEpisode(AStarPolicy(sim_cfg.robot, **method.kwargs))
    if method.name == "orca":
        from socialwm.baselines.orca import ORCAPolicy
        return PerEpisode(ORCAPolicy(sim_cfg.robot, sim_cfg.humans, **method.kwargs))
    if method.name in ("ppo_pointnav", "falcon", "navthinker"):
        from socialwm.rl.eval_policy import RLPolicy
        return RLPolicy(sim_cfg, name=method.name, **method.kwargs)
    from socialwm.planner.social_wm import build_social_wm
    return build_social_wm(sim_cfg, **method.kwargs)


def file_digest(path) -> str:
    return io.sha256_file(path)[:16] if Path(path).is_file() else "missing"


def run_hash(method: MethodSpec, sim_cfg, goal_setting: str, spacing_m: float) -> str:
    """Identity of an evaluation run: method arguments (checkpoint files by content), env, goal."""
    from socialwm.config import to_dict

    def norm(v):
        if dataclasses.is_dataclass(v):
            scope = {f.name: f.metadata.get("goals", GOALS) for f in dataclasses.fields(v)}
            return {k: x for k, x in to_dict(v).items() if goal_setting in scope[k]}
        if isinstance(v, (str, Path)) and str(v).endswith((".pt", ".pth")):
            return file_digest(v)
        return v

    blob = json.dumps({"method": method.name, "kwargs": {k: norm(v) for k, v in sorted(method.kwargs.items())},
                       "sim": to_dict(sim_cfg), "goal": goal_setting, "spacing_m": spacing_m},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def episode_context(env, info: dict, spec: dict, goal_setting: str, spacing_m: float) -> EpisodeContext:
    """The goal, the reference route, the topological memory and the goal images of an episode."""
    from socialwm.eval.topomap import TopologicalMemory, render_goal_image, render_node_images
    from socialwm.sim.geodesic import get_grid

    route = np.asarray(info["route"], np.float64)
    nodes = TopologicalMemory.from_route(route, spacing_m)
    memory = nodes if goal_setting in SUBGOAL_GOALS else None
    images = {}
    if goal_setting in IMAGE_GOALS:
        scene, cam = env.unwrapped.scene, env.unwrapped.cfg.camera
        images["final"] = render_goal_image(nodes, scene, cam, scene.family)
        if memory is not None:
            images["nodes"] = render_node_images(memory, scene, cam, scene.family)
    core = env.unwrapped.core
    grid = get_grid(core.scene, core.cfg.robot.radius_m, core.cfg.grid_res_m)
    return EpisodeContext(spec=spec, goal_setting=goal_setting, goal_xy=np.asarray(info["goal"], np.float64),
                          route=route, memory=memory, goal_images=images, nav_grid=grid, goal_field=core.field)


class _Episode:
    """One episode in play on its env: its state and the log so far."""

    def __init__(self, env, policy, spec: dict, goal_setting: str, spacing_m: float):
        self.env, self.spec = env, spec
        self.obs, self.info = env.reset(seed=int(spec["seed"]), options={"episode": spec})
        self.ctx = episode_context(env, self.info, spec, goal_setting, spacing_m)
        self.state = policy.start(self.ctx)
        self.robot, self.humans = [self.info["robot_pose"]], [self.info["humans"]]
        self.actions, self.realized, self.wall, self.latency = [], [], [], []
        self.terminated = self.truncated = False

    def step(self, action, latency_ms: float) -> bool:
        """Apply the action; True when the episode has ended."""
        self.latency.append(latency_ms)
        self.obs, _, self.terminated, self.truncated, info = self.env.step(np.asarray(action, np.float64).reshape(3))
        self.info = info
        self.robot.append(info["robot_pose"])
        self.humans.append(info["humans"])
        self.actions.append(info["nominal_action"])
        self.realized.append(info["realized_action"])
        self.wall.append(info["wall_contact"])
        return self.terminated or self.truncated

    def log(self, policy) -> dict:
        info, n_h = self.info, np.asarray(self.humans[0]).shape[0]
        log = {
            "robot": np.asarray(self.robot, np.float64),
            "humans": np.asarray(self.humans, np.float64).reshape(len(self.robot), n_h, 2),
            "actions": np.asarray(self.actions, np.float64).reshape(-1, 3),
            "realized": np.asarray(self.realized, np.float64).reshape(-1, 3),
            "wall_contact": np.asarray(self.wall, bool),
            "latency_ms": np.asarray(self.latency, np.float32),
            "goal": np.asarray(info["goal"], np.float64),
            "scene": np.array(info["scene_id"]),
            "episode_id": np.array(self.spec["episode_id"]),
            "geodesic_length_m": np.array(float(info["route_length_m"])),
            "route": np.asarray(self.ctx.route, np.float32),
            # the env's own verdict at the last step, to cross-check the metrics recomputed from the log
            "env_success": np.array(bool(info.get("success", False))),
            "env_collision": np.array(bool(info["collision"]) and bool(self.terminated)),
            "env_truncated": np.array(bool(self.truncated)),
        }
        log.update({k: np.asarray(v) for k, v in policy.episode_log(self.state).items()})
        return log


def run_episodes(envs: list, policy, specs: list[dict], goal_setting: str, spacing_m: float):
    """Play `specs` (each replayed exactly) with a BatchPolicy, len(envs) episodes in lockstep, the next
    spec starting on the env an episode frees; yields (spec, log arrays (module docstring)) as they end."""
    if goal_setting not in GOALS:
        raise ValueError(f"goal_setting must be one of {GOALS}, got {goal_setting!r}")
    pending, slots = list(specs)[::-1], [None] * len(envs)
    while True:
        for i, env in enumerate(envs):
            if slots[i] is None and pending:
                slots[i] = _Episode(env, policy, pending.pop(), goal_setting, spacing_m)
        active = [ep for ep in slots if ep is not None]
        if not active:
            return
        t0 = time.perf_counter()
        actions = policy.act_batch([ep.state for ep in active], [ep.obs for ep in active], [ep.info for ep in active])
        latency_ms = 1000.0 * (time.perf_counter() - t0) / len(active)
        for ep, action in zip(active, actions):
            if ep.step(action, latency_ms):
                slots[slots.index(ep)] = None
                yield ep.spec, ep.log(policy)


# ---- worker processes -------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(method: MethodSpec, sim_cfg, threads: int, batch_episodes: int = 1, done=None):
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(max(threads, 1))
    import torch

    torch.set_num_threads(max(threads, 1))
    from socialwm.sim.env import SocialNavEnv

    policy = build_policy(method, sim_cfg)
    envs = [SocialNavEnv(sim_cfg, mode="eval", render_obs=policy.needs_rgb) for _ in range(batch_episodes)]
    _WORKER.update(policy=policy, envs=envs, done=getattr(done, "put", done))   # a queue or a callable


def _play(task) -> list[str]:
    """task: (jobs [(spec, npz path)], goal_setting, spacing_m, run_hash); plays them in lockstep."""
    jobs, goal_setting, spacing_m, rhash = task
    paths = {spec["episode_id"]: path for spec, path in jobs}
    for spec, log in run_episodes(_WORKER["envs"], _WORKER["policy"], [spec for spec, _ in jobs], goal_setting,
                                  spacing_m):
        log["run_hash"] = np.array(rhash)
        io.savez(paths[spec["episode_id"]], compressed=True, **log)
        if _WORKER["done"] is not None:
            _WORKER["done"](spec["episode_id"])
    return list(paths)


def _is_current(path: Path, rhash: str) -> bool:
    try:
        with np.load(path, allow_pickle=False) as z:
            return "run_hash" in z.files and str(z["run_hash"]) == rhash
    except Exception:  # corrupt or half-written: replay it
        return False


def evaluate(method: MethodSpec, sim_cfg, episodes: list[dict], goal_setting: str, out_dir,
             spacing_m: float = 1.0, workers: int = 0, threads: int = 1, progress: bool = True,
             thresholds: dict | None = None, reuse_from=(), batch_episodes: int = 1) -> dict:
    """Play `episodes` with `method` under `goal_setting`; write logs + metrics.json; return metrics.

    reuse_from: other runs' output folders; an episode log there with this run's identity (the same
    method, arguments, env and goal) is copied instead of replayed (the ablations reuse stage 07's).
    batch_episodes: episodes each process steps in lockstep (module docstring)."""
    import queue
    import shutil

    from tqdm import tqdm

    out_dir = Path(out_dir)
    ep_dir = out_dir / "episodes"
    ep_dir.mkdir(parents=True, exist_ok=True)
    rhash = run_hash(method, sim_cfg, goal_setting, spacing_m)
    wanted = {spec["episode_id"]: ep_dir / f"{spec['episode_id']}.npz" for spec in episodes}
    for stale in ep_dir.glob("*.npz"):
        if stale.stem not in wanted:
            stale.unlink()
    for path in wanted.values():
        source = next((Path(d) / "episodes" / path.name for d in reuse_from
                       if _is_current(Path(d) / "episodes" / path.name, rhash)), None)
        if source is not None and not _is_current(path, rhash):
            with io.atomic_path(path) as tmp:
                shutil.copyfile(source, tmp)
    todo = [(spec, str(wanted[spec["episode_id"]])) for spec in episodes
            if not _is_current(wanted[spec["episode_id"]], rhash)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    batch = max(1, int(batch_episodes))
    shares = [[job] for job in todo] if batch == 1 else [todo[w::workers] for w in range(workers)]
    tasks = [(share, goal_setting, spacing_m, rhash) for share in shares if share]
    bar = tqdm(total=len(episodes), initial=len(episodes) - len(todo), disable=not progress,
               desc=f"{goal_setting}/{method.name}", unit="ep")
    if todo:
        if workers == 1:
            _init_worker(method, sim_cfg, threads, batch, done=lambda _: bar.update())
            _play((todo, goal_setting, spacing_m, rhash))
        else:
            ctx = mp.get_context("spawn")     # torch and fork do not mix; each worker loads its models once
            done = ctx.Queue()
            with ctx.Pool(workers, initializer=_init_worker,
                          initargs=(method, sim_cfg, threads, batch, done)) as pool:
                result = pool.map_async(_play, tasks, chunksize=1)
                while not result.ready():
                    try:
                        done.get(timeout=0.5)
                        bar.update()
                    except queue.Empty:
                        pass
                result.get()                  # a worker's error surfaces here
    bar.close()
    return write_metrics(out_dir, [spec["episode_id"] for spec in episodes], rhash, method.name,
                         goal_setting, thresholds or {})


def write_metrics(out_dir, episode_ids: list[str], rhash: str, method: str, goal_setting: str,
                  thresholds: dict) -> dict:
    """metrics.json and episodes.csv, recomputed from the npz logs."""
    out_dir = Path(out_dir)
    rows, latency = [], []
    for eid in episode_ids:
        path = out_dir / "episodes" / f"{eid}.npz"
        if not _is_current(path, rhash):
            raise ArtifactError(f"{path}: episode log missing or from another run; rerun the eval stage")
        row = metrics_from_npz(path, **thresholds)
        with np.load(path, allow_pickle=False) as z:
            lat = z["latency_ms"]
            row.update(episode_id=eid, scene=str(z["scene"]), n_humans=int(z["humans"].shape[1]),
                       geodesic_length_m=float(z["geodesic_length_m"]))
            if "fallback" in z.files and len(z["fallback"]):
                row["fallback_rate"] = float(np.mean(z["fallback"][: row["steps"]]))
        latency.append(lat)
        rows.append(row)
    frame = pd.DataFrame(rows)
    metrics = aggregate(frame)
    lat = np.concatenate(latency) if latency else np.zeros(0)
    metrics["latency_ms"] = {"median": float(np.median(lat)) if lat.size else None,
                             "p95": float(np.percentile(lat, 95)) if lat.size else None,
                             "steps": int(lat.size)}
    metrics.update(method=method, goal=goal_setting, run_hash=rhash,
                   mean_steps=float(frame["steps"].mean()))
    if "fallback_rate" in frame:
        metrics["fallback_rate"] = float(frame["fallback_rate"].mean())
    with io.atomic_path(out_dir / "episodes.csv") as tmp:
        frame.to_csv(tmp, index=False)
    io.write_json(out_dir / "metrics.json", metrics)
    return metrics
