"""Stage 04's goal-localiser training: the depth CNN on the collected frames, its calibration on views
without pedestrians, and the localisation of val-scene route nodes for the report.

Targets: the depth camera's row at each frame's robot pose (`socialwm.sim.render.depth_scan_batch` on the
scene's walls and the frame's pedestrians, `rays` rays over the camera's field of view): what the learned
baselines' depth sensor reads at that frame. Inputs: the frame as the planner sees it (the collection's
JPEG), resized to input_height x rays. One run of `socialwm.training.Trainer` in <out>/ (checkpoint per
epoch, resumable, seeded). Goal images carry no pedestrians while the frames do, so after training the
depth is scaled by the median ratio of true to predicted depth on `calibration_views` val-scene views
rendered without pedestrians at collected poses.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from socialwm import io
from socialwm.collect import decode_jpeg_rgb, read_shard_meta
from socialwm.device import resolve_device
from socialwm.localiser.config import LocaliserConfig, TrainLocaliserConfig
from socialwm.localiser.model import DepthFromRGB
from socialwm.training import Trainer, param_groups, seed_of, torch_threads

log = logging.getLogger(__name__)


class DepthFrames:
    """Every (resized frame, depth row) of one split, held in RAM: x (F, h, w, 3) uint8, depth (F, R) float32."""

    def __init__(self, x: np.ndarray, depth: np.ndarray):
        self.x, self.depth = x, depth

    def __len__(self) -> int:
        return len(self.x)

    def batch(self, rows: np.ndarray, device="cpu") -> dict[str, torch.Tensor]:
        rows = np.asarray(rows, np.int64)
        return {"x": DepthFromRGB.to_input(self.x[rows]).to(device),
                "log_depth": torch.from_numpy(np.log(np.clip(self.depth[rows], 0.05, None))).to(device)}


def load_frames(collect_dir, split: str, model: DepthFromRGB, sim_cfg, max_frames: int = 0,
                progress: bool = True) -> DepthFrames:
    """The split's frames (every k-th, k chosen so that at most `max_frames` remain; 0 = all) and their depth rows."""
    from socialwm.sim.render import depth_scan_batch, ray_offsets
    from socialwm.sim.scene import scene_from_id

    cfg, collect_dir = model.cfg, Path(collect_dir)
    entries = [e for e in read_shard_meta(collect_dir) if e.get("split") == split]
    if not entries:
        raise io.artifact_error(collect_dir / "shards.json", f"no '{split}' shards", "collect", missing=True)
    total = sum(int(e["frames"]) for e in entries)
    stride = max(1, math.ceil(total / max_frames)) if max_frames else 1
    xc = ray_offsets(cfg.rays, sim_cfg.camera.hfov_deg)
    xs, depths = [], []
    for entry in tqdm(entries, desc=f"localiser frames ({split})", disable=not progress, leave=False):
        path = collect_dir / entry["file"]
        z = io.load_npz(path, "collect shard", "collect",
                        keys=("frames_jpeg", "frame_offsets", "ep_frame_start", "robot", "humans", "scene"))
        starts = z["ep_frame_start"]
        for e in range(len(starts) - 1):
            frames = np.arange(int(starts[e]), int(starts[e + 1]))
            frames = frames[frames % stride == 0]
            if not len(frames):
                continue
            walls = scene_from_id(str(z["scene"][e])).walls
            humans = [h[~np.isnan(h[:, 0])] for h in z["humans"][frames].astype(np.float64)]
            depths.append(depth_scan_batch([walls] * len(frames), z["robot"][frames].astype(np.float64), humans, xc,
                                           cfg.max_depth_m, sim_cfg.humans.radius_m))
            xs.append(model.resize([decode_jpeg_rgb(z["frames_jpeg"], z["frame_offsets"], int(i), str(path))
                                    for i in frames]))
    return DepthFrames(np.concatenate(xs), np.concatenate(depths).astype(np.float32))


def loss_fn(model: DepthFromRGB):
    def loss(batch, generator, step):
        err = (model(batch["x"]) - batch["log_depth"]).abs()
        return {"loss": err.mean()}
    return loss


def calibration_views(sim_cfg, collect_dir, n: int, seed: int, jpeg_quality: int):
    """n val-scene views rendered without pedestrians at collected robot poses, JPEG round-tripped at the
    collection's quality, and their true depth rows: ((n, H, W, 3) uint8, (n, R) float64 at `rays`)."""
    from socialwm.eval.topomap import render_views
    from socialwm.sim.scene import make_scene

    entries = [e for e in read_shard_meta(collect_dir) if e.get("split") == "val"]
    rng = np.random.default_rng(seed_of(seed, "localiser-calibration"))
    picks = []
    for entry in entries:
        z = io.load_npz(Path(collect_dir) / entry["file"], "collect shard", "collect",
                        keys=("robot", "ep_frame_start", "scene"))
        ep = np.searchsorted(z["ep_frame_start"], np.arange(len(z["robot"])), side="right") - 1
        for i in range(len(z["robot"])):
            picks.append((str(z["scene"][ep[i]]), z["robot"][i].astype(np.float64)))
    order = rng.permutation(len(picks))[:n]
    by_scene: dict[str, list] = {}
    for k in order:
        by_scene.setdefault(picks[k][0], []).append(picks[k][1])
    images, scene_poses = [], []
    for scene_id, poses in by_scene.items():
        family, split, index = scene_id.rsplit("-", 2)
        scene = make_scene(family, split, int(index), sim_cfg.appearance)   # the look the collection rendered
        images.append(render_views(np.stack(poses), scene, sim_cfg.camera, jpeg_quality=jpeg_quality))
        scene_poses += [(scene, p) for p in poses]
    return np.concatenate(images), scene_poses


def calibrate(model: DepthFromRGB, sim_cfg, collect_dir, n: int, seed: int, jpeg_quality: int) -> dict:
    """Set model.scale to the median ratio of true to predicted depth over the rays of `calibration_views`
    that hit something; returns the numbers before and after."""
    from socialwm.sim.render import depth_scan, ray_offsets

    if n <= 0:
        return {"views": 0, "scale": 1.0}
    images, poses = calibration_views(sim_cfg, collect_dir, n, seed, jpeg_quality)
    xc = ray_offsets(model.cfg.rays, sim_cfg.camera.hfov_deg)
    true = np.stack([depth_scan(s.walls, p, np.zeros((0, 2)), xc, model.cfg.max_depth_m) for s, p in poses])
    model.scale.fill_(1.0)
    pred = model.predict(images)
    hit = true < model.cfg.max_depth_m - 1e-3
    scale = float(np.median(true[hit] / pred[hit])) if hit.any() else 1.0
    model.scale.fill_(scale)
    after = model.predict(images)
    rel = lambda p: float(np.median(np.abs(p[hit] - true[hit]) / true[hit])) if hit.any() else float("nan")
    return {"views": int(len(images)), "scale": scale, "median_rel_error_before": rel(pred),
            "median_rel_error_after": rel(after), "median_abs_error_m": float(np.median(np.abs(after[hit] - true[hit])))
            if hit.any() else float("nan")}


def evaluate_routes(model: DepthFromRGB, sim_cfg, n_episodes: int, spacing_m: float, seed: int,
                    jpeg_quality: int) -> dict:
    """Localise the route nodes of `n_episodes` val-scene episodes (node views rendered as goal images are)
    from their predicted depth: the node errors [m] and the final node's."""
    from socialwm.eval.topomap import TopologicalMemory, render_views
    from socialwm.localiser.matcher import WallMatcher
    from socialwm.sim.env import SocialNavEnv
    from socialwm.sim.geodesic import get_grid

    if n_episodes <= 0:
        return {"episodes": 0}
    env = SocialNavEnv(dataclasses.replace(sim_cfg, split="val"), mode="eval", render_obs=False)
    node_err, final_err, seconds = [], [], []
    for e in range(n_episodes):
        _, info = env.reset(seed=seed_of(seed, "localiser-eval", e))
        scene = env.unwrapped.scene
        memory = TopologicalMemory.from_route(np.asarray(info["route"], np.float64), spacing_m)
        images = render_views(memory.node_poses, scene, sim_cfg.camera, jpeg_quality=jpeg_quality)
        t0 = time.perf_counter()
        matcher = WallMatcher(scene.walls, get_grid(scene, sim_cfg.robot.radius_m, sim_cfg.grid_res_m), model.cfg,
                              sim_cfg.camera.hfov_deg)
        poses, _ = matcher.localise_route(model.predict(images), info["robot_pose"][:2], spacing_m)
        seconds.append(time.perf_counter() - t0)
        err = np.hypot(*(poses[1:, :2] - memory.node_poses[1:, :2]).T)
        node_err += err.tolist()
        final_err.append(float(err[-1]) if len(err) else 0.0)
    node_err, final_err = np.asarray(node_err), np.asarray(final_err)
    return {"episodes": n_episodes, "nodes": int(len(node_err)),
            "node_median_m": float(np.median(node_err)) if len(node_err) else float("nan"),
            "node_within_0.2m": float((node_err <= 0.2).mean()) if len(node_err) else float("nan"),
            "node_within_0.5m": float((node_err <= 0.5).mean()) if len(node_err) else float("nan"),
            "final_median_m": float(np.median(final_err)), "final_within_0.2m": float((final_err <= 0.2).mean()),
            "final_within_0.5m": float((final_err <= 0.5).mean()),
            "seconds_per_episode": float(np.median(seconds))}


def train_localiser(collect_dir, out_dir, sim_cfg, cfg: LocaliserConfig, train_cfg: TrainLocaliserConfig,
                    jpeg_quality: int, spacing_m: float) -> dict:
    """Train, calibrate and evaluate; writes <out>/model.pt, history.json, checkpoint.pt. Returns the summary."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    device = resolve_device(train_cfg.device)
    t0 = time.perf_counter()
    with torch_threads(train_cfg.num_threads):
        torch.manual_seed(seed_of(train_cfg.seed, "localiser-init"))
        model = DepthFromRGB(cfg).to(device)
        train = load_frames(collect_dir, "train", model, sim_cfg, train_cfg.max_train_frames, train_cfg.progress)
        val = load_frames(collect_dir, "val", model, sim_cfg, train_cfg.max_train_frames, train_cfg.progress)
        fingerprint = {"config": asdict(cfg), "train": {k: v for k, v in asdict(train_cfg).items()
                                                       if k not in ("progress", "num_threads", "device")},
                       "frames": [len(train), len(val)]}
        trainer = Trainer("localiser", model, train, val, train_cfg, train_cfg.epochs, out_dir, device, fingerprint,
                          param_groups(model.named_parameters(), train_cfg.weight_decay), tag=("localiser",),
                          val_tag=("localiser-val",), val_seed=("localiser-val-seed",), full_batches=True, logger=log)
        trainer.run(loss_fn(model))
        trainer.write_history()
        train_s = time.perf_counter() - t0
        model = model.cpu().eval()
        calibration = calibrate(model, sim_cfg, collect_dir, train_cfg.calibration_views, train_cfg.seed, jpeg_quality)
        model.save(out_dir / "model.pt", calibration=calibration)
        routes = evaluate_routes(model, sim_cfg, train_cfg.eval_episodes, spacing_m, train_cfg.seed, jpeg_quality)
    last = trainer.history[-1]["val"] if trainer.history else {}
    return {"complete": trainer.complete, "truncated": trainer.truncated, "epochs": len(trainer.history),
            "history": trainer.history, "train_frames": len(train), "val_frames": len(val),
            "val_log_depth_l1": last.get("loss"), "calibration": calibration, "routes": routes,
            "parameters": sum(p.numel() for p in model.parameters()), "train_s": round(train_s, 1)}
