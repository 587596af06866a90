"""One episode runner for every method (docs/metrics.md, docs/artifacts.md).

`evaluate` plays a fixed list of test episodes with one method and one goal setting, in parallel
over processes (each builds its env and its policy once), and writes

    <out_dir>/episodes/<episode_id>.npz   robot (T+1,3), humans (T+1,N,2), actions (T,3) nominal,
                                          realized (T,3), wall_contact (T,), latency_ms (T,), goal (2,),
                                          scene, geodesic_length_m, run_hash, + the method's own logs
    <out_dir>/episodes.csv                the per-episode metrics recomputed from those logs
    <out_dir>/metrics.json                docs/artifacts.md: rates, ci95, latency_ms {median, p95}

Logs are written atomically one episode at a time; a rerun with the same `run_hash` keeps the
episodes already played (an interrupted evaluation resumes), a different hash replays them.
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
from socialwm.eval.policy import EpisodeContext
from socialwm.metrics import aggregate, metrics_from_npz


@dataclass(frozen=True)
class MethodSpec:
    """A method by name plus the picklable arguments its builder takes (configs, checkpoint paths)."""

    name: str
    kwargs: dict = field(default_factory=dict)


def build_policy(method: MethodSpec, sim_cfg):
    """The Policy object of a method (the one registry of evaluated methods)."""
    if method.name == "astar":
        from socialwm.baselines.astar import AStarPolicy
        return AStarPolicy(sim_cfg.robot, **method.kwargs)
    if method.name == "orca":
        from socialwm.baselines.orca import ORCAPolicy
        return ORCAPolicy(sim_cfg.robot, sim_cfg.humans, **method.kwargs)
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


def run_episode(env, policy, spec: dict, goal_setting: str, spacing_m: float) -> dict:
    """Play one episode (replayed exactly from `spec`) -> its log arrays (module docstring)."""
    if goal_setting not in GOALS:
        raise ValueError(f"goal_setting must be one of {GOALS}, got {goal_setting!r}")
    obs, info = env.reset(seed=int(spec["seed"]), options={"episode": spec})
    ctx = episode_context(env, info, spec, goal_setting, spacing_m)
    policy.reset(ctx)
    robot, humans = [info["robot_pose"]], [info["humans"]]
    actions, realized, wall, latency = [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        action = np.asarray(policy.act(obs, info), np.float64).reshape(3)
        latency.append(1000.0 * (time.perf_counter() - t0))
        obs, _, terminated, truncated, info = env.step(action)
        robot.append(info["robot_pose"])
        humans.append(info["humans"])
        actions.append(info["nominal_action"])
        realized.append(info["realized_action"])
        wall.append(info["wall_contact"])
    n_h = np.asarray(humans[0]).shape[0]
    log = {
        "robot": np.asarray(robot, np.float64),
        "humans": np.asarray(humans, np.float64).reshape(len(robot), n_h, 2),
        "actions": np.asarray(actions, np.float64).reshape(-1, 3),
        "realized": np.asarray(realized, np.float64).reshape(-1, 3),
        "wall_contact": np.asarray(wall, bool),
        "latency_ms": np.asarray(latency, np.float32),
        "goal": np.asarray(info["goal"], np.float64),
        "scene": np.array(info["scene_id"]),
        "episode_id": np.array(spec["episode_id"]),
        "geodesic_length_m": np.array(float(info["route_length_m"])),
        "route": np.asarray(ctx.route, np.float32),
        # the env's own verdict at the last step, to cross-check the metrics recomputed from the log
        "env_success": np.array(bool(info.get("success", False))),
        "env_collision": np.array(bool(info["collision"]) and bool(terminated)),
        "env_truncated": np.array(bool(truncated)),
    }
    extras = getattr(policy, "episode_log", None)
    if extras is not None:
        log.update({k: np.asarray(v) for k, v in extras().items()})
    return log


# ---- worker processes -------------------------------------------------------------------------
_WORKER: dict = {}


def _init_worker(method: MethodSpec, sim_cfg, threads: int):
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(max(threads, 1))
    import torch

    torch.set_num_threads(max(threads, 1))
    from socialwm.sim.env import SocialNavEnv

    policy = build_policy(method, sim_cfg)
    _WORKER.update(policy=policy, env=SocialNavEnv(sim_cfg, mode="eval", render_obs=policy.needs_rgb))


def _play(job) -> str:
    spec, goal_setting, spacing_m, path, rhash = job
    import torch

    torch.manual_seed(int(spec["seed"]))           # the one seed of a method's randomness per episode
    log = run_episode(_WORKER["env"], _WORKER["policy"], spec, goal_setting, spacing_m)
    log["run_hash"] = np.array(rhash)
    io.savez(path, compressed=True, **log)
    return spec["episode_id"]


def _is_current(path: Path, rhash: str) -> bool:
    try:
        with np.load(path, allow_pickle=False) as z:
            return "run_hash" in z.files and str(z["run_hash"]) == rhash
    except Exception:  # corrupt or half-written: replay it
        return False


def evaluate(method: MethodSpec, sim_cfg, episodes: list[dict], goal_setting: str, out_dir,
             spacing_m: float = 1.0, workers: int = 0, threads: int = 1, progress: bool = True,
             thresholds: dict | None = None, reuse_from=()) -> dict:
    """Play `episodes` with `method` under `goal_setting`; write logs + metrics.json; return metrics.

    reuse_from: other runs' output folders; an episode log there with this run's identity (the same
    method, arguments, env and goal) is copied instead of replayed (the ablations reuse stage 06's)."""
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
    todo = [(spec, goal_setting, spacing_m, str(wanted[spec["episode_id"]]), rhash)
            for spec in episodes if not _is_current(wanted[spec["episode_id"]], rhash)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(todo) or 1))
    bar = tqdm(total=len(episodes), initial=len(episodes) - len(todo), disable=not progress,
               desc=f"{goal_setting}/{method.name}", unit="ep")
    if todo:
        if workers == 1:
            _init_worker(method, sim_cfg, threads)
            for job in todo:
                _play(job)
                bar.update()
        else:
            ctx = mp.get_context("spawn")     # torch and fork do not mix; each worker loads its models once
            with ctx.Pool(workers, initializer=_init_worker, initargs=(method, sim_cfg, threads)) as pool:
                for _ in pool.imap_unordered(_play, todo):
                    bar.update()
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
