"""Offline data collection under the keep-out gate (paper section 4.2, docs/simulator.md, docs/artifacts.md).

A noisy behaviour policy drives the simulator in collection mode. It strings together action
chunks of varied intent (proceed along the route, turn, wait, bypass sideways, head toward a
pedestrian) so that the gate cuts a realistic share of nominal commands. Episodes are grouped
into shards; each shard is written atomically and skipped on a rerun when it already exists
with the same configuration, so an interrupted collection resumes where it stopped.

Shard layout (`shards/shard_XXXXX.npz`, F frames of E episodes, frame i of episode e is row
``ep_frame_start[e] + i``):
    frames_jpeg (B,) uint8    concatenated JPEG bytes of every RGB frame
    frame_offsets (F+1,) int64 byte offsets into frames_jpeg
    ep_frame_start (E+1,) int64
    robot (F,3) float32        pose x, y [m], yaw [rad] at each frame
    nominal (F,3) float32      body-frame command (fwd, lat [m], yaw [rad]) issued at the frame
    realized (F,3) float32     realized action: pose change to the next frame, body frame
    blocked (F,) bool          the gate cut the translation of that command
    wall_contact (F,) bool     the robot touched a wall during that step
    has_next (F,) bool         False on an episode's last frame (nominal/realized are zero there)
    humans (F,Nmax,2) float32  human positions, NaN-padded (evaluation and plots only)
    goal (E,2), start (E,3), geodesic_m (E,), n_humans (E,), episode_id (E,), scene (E,) str,
    split (E,) str, n_steps (E,)
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from socialwm import io
from socialwm.sim.config import CollectConfig

CHUNK_MODES = ("proceed", "turn", "wait", "bypass", "toward_human")
# In-place intents command no translation at all (as Habitat's stop and turn actions): noise
# perturbs their yaw only. A few centimetres of translation noise on a wait that the gate then cuts
# to zero makes a "blocked" label no image can resolve (a 2-3 cm command barely changes the frame).
IN_PLACE_MODES = ("turn", "wait")
# Bumped when the behaviour policy changes what it commands, so that shards of an older policy
# are not kept on a rerun with the same configuration.
BEHAVIOUR_VERSION = 2


class BehaviourPolicy:
    """Noisy route follower with intent chunks. Uses privileged human positions only to pick a
    pedestrian to head for (that is what provokes gate events); models never see them."""

    def __init__(self, robot_cfg, cfg: CollectConfig, rng: np.random.Generator):
        from socialwm.baselines.route_follower import RouteFollower

        self.robot = robot_cfg
        self.cfg = cfg
        self.rng = rng
        self.follower = RouteFollower(robot_cfg)
        probs = np.asarray(cfg.chunk_probs, dtype=float)
        self.probs = probs / probs.sum()
        self.low, self.high = np.array(robot_cfg.action_low), np.array(robot_cfg.action_high)
        self.mode, self.left, self.param = "proceed", 0, 0.0

    def reset(self):
        self.follower.reset()
        self.left = 0

    def _new_chunk(self):
        self.mode = CHUNK_MODES[self.rng.choice(len(CHUNK_MODES), p=self.probs)]
        self.left = int(self.rng.integers(self.cfg.chunk_min_steps, self.cfg.chunk_max_steps + 1))
        self.param = float(self.rng.choice([-1.0, 1.0]))  # side for bypass / direction for turn

    def act(self, info: dict) -> np.ndarray:
        if self.left <= 0:
            self._new_chunk()
        self.left -= 1
        base = np.asarray(self.follower.act(info), dtype=float)
        pose = np.asarray(info["robot_pose"], dtype=float)
        if self.mode == "proceed":
            action = base
        elif self.mode == "turn":
            action = np.array([0.0, 0.0, self.param * self.high[2] * self.rng.uniform(0.5, 1.0)])
        elif self.mode == "wait":
            action = np.zeros(3)
        elif self.mode == "bypass":
            action = base + np.array([0.0, self.param * self.high[1], 0.0])
        else:  # toward_human: drive at the nearest pedestrian (the gate will stop the robot)
            humans = np.asarray(info["humans"], dtype=float).reshape(-1, 2)
            if len(humans) == 0:
                action = base
            else:
                rel = humans - pose[:2]
                target = rel[np.argmin(np.linalg.norm(rel, axis=1))]
                bearing = np.arctan2(target[1], target[0]) - pose[2]
                bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
                fwd = self.high[0] if abs(bearing) < 0.6 else 0.3 * self.high[0]
                action = np.array([fwd, 0.0, np.clip(bearing, -self.high[2], self.high[2])])
        noise = self.rng.normal(0.0, self.cfg.action_noise, 3) * (self.high - self.low) / 2
        if self.mode in IN_PLACE_MODES:
            noise[:2] = 0.0
        return np.clip(action + noise, self.low, self.high).astype(np.float32)


def config_hash(sim_cfg, cfg: CollectConfig) -> str:
    from socialwm.config import to_dict

    blob = json.dumps({"sim": to_dict(sim_cfg), "collect": to_dict(cfg), "behaviour": BEHAVIOUR_VERSION},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ShardTask:
    index: int
    split: str
    episode_ids: tuple[int, ...]
    n_scenes: int


def plan_shards(cfg: CollectConfig) -> list[ShardTask]:
    """Train shards first, then val; episode e of a split uses scene e mod n_scenes."""
    tasks, index = [], 0
    for split, n_eps, n_scenes in (("train", cfg.train_episodes, cfg.train_scenes),
                                   ("val", cfg.val_episodes, cfg.val_scenes)):
        for start in range(0, n_eps, cfg.episodes_per_shard):
            ids = tuple(range(start, min(start + cfg.episodes_per_shard, n_eps)))
            tasks.append(ShardTask(index, split, ids, n_scenes))
            index += 1
    return tasks


def episode_seed(cfg: CollectConfig, split: str, episode_id: int) -> int:
    return int.from_bytes(hashlib.sha256(f"{cfg.seed}/{split}/{episode_id}".encode()).digest()[:4], "little")


def run_episode(env, policy: BehaviourPolicy, seed: int, scene_index: int, max_steps: int, jpeg_quality: int):
    """Roll one collection episode; returns a dict of per-frame arrays and episode fields."""
    obs, info = env.reset(seed=seed, options={"scene_index": scene_index})
    policy.reset()
    geodesic_m = float(info["route_length_m"])  # string-pulled shortest path: SPL's l
    frames, poses, humans = [obs["rgb"]], [info["robot_pose"]], [info["humans"]]
    nominal, realized, blocked, wall = [], [], [], []
    for _ in range(max_steps):
        action = policy.act(info)
        obs, _, terminated, truncated, info = env.step(action)
        nominal.append(action)
        realized.append(info["realized_action"])
        blocked.append(info["blocked"])
        wall.append(info["wall_contact"])
        frames.append(obs["rgb"])
        poses.append(info["robot_pose"])
        humans.append(info["humans"])
        if terminated or truncated:
            break
    jpegs = [io.encode_jpeg(f, jpeg_quality) for f in frames]
    return dict(
        jpegs=jpegs,
        robot=np.asarray(poses, np.float32),
        humans=np.asarray(humans, np.float32).reshape(len(poses), -1, 2),
        nominal=np.asarray(nominal, np.float32).reshape(-1, 3),
        realized=np.asarray(realized, np.float32).reshape(-1, 3),
        blocked=np.asarray(blocked, bool),
        wall_contact=np.asarray(wall, bool),
        goal=np.asarray(info["goal"], np.float32),
        start=np.asarray(poses[0], np.float32),
        scene=str(info["scene_id"]),
        geodesic_m=geodesic_m,
    )


def _pack_shard(task: ShardTask, episodes: list[dict], chash: str) -> dict[str, np.ndarray]:
    n_max = max([e["humans"].shape[1] for e in episodes] + [1])
    lengths = [len(e["jpegs"]) for e in episodes]
    ep_frame_start = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    n_frames = int(ep_frame_start[-1])
    jpeg_sizes = [len(j) for e in episodes for j in e["jpegs"]]
    humans = np.full((n_frames, n_max, 2), np.nan, np.float32)
    nominal = np.zeros((n_frames, 3), np.float32)
    realized = np.zeros((n_frames, 3), np.float32)
    blocked = np.zeros(n_frames, bool)
    wall_contact = np.zeros(n_frames, bool)
    has_next = np.zeros(n_frames, bool)
    for e, s in zip(episodes, ep_frame_start[:-1]):
        t = len(e["nominal"])
        humans[s:s + t + 1, :e["humans"].shape[1]] = e["humans"]
        nominal[s:s + t], realized[s:s + t], blocked[s:s + t] = e["nominal"], e["realized"], e["blocked"]
        wall_contact[s:s + t] = e["wall_contact"]
        has_next[s:s + t] = True
    return dict(
        frames_jpeg=np.concatenate([j for e in episodes for j in e["jpegs"]]).astype(np.uint8),
        frame_offsets=np.concatenate([[0], np.cumsum(jpeg_sizes)]).astype(np.int64),
        ep_frame_start=ep_frame_start,
        robot=np.concatenate([e["robot"] for e in episodes]),
        nominal=nominal, realized=realized, blocked=blocked, wall_contact=wall_contact,
        has_next=has_next, humans=humans,
        goal=np.stack([e["goal"] for e in episodes]),
        start=np.stack([e["start"] for e in episodes]),
        geodesic_m=np.array([e["geodesic_m"] for e in episodes], np.float32),
        n_humans=np.array([e["humans"].shape[1] for e in episodes], np.int32),
        n_steps=np.array([len(e["nominal"]) for e in episodes], np.int32),
        episode_id=np.array(task.episode_ids, np.int64),
        scene=np.array([e["scene"] for e in episodes]),
        split=np.array([task.split] * len(episodes)),
        config_hash=np.array(chash),
    )


def collect_shard(task: ShardTask, sim_cfg, cfg: CollectConfig, out_dir: str) -> dict[str, Any]:
    """Collect one shard (in a worker process) unless it already exists with this config."""
    import dataclasses

    from socialwm.sim.env import SocialNavEnv

    path = Path(out_dir) / "shards" / f"shard_{task.index:05d}.npz"
    chash = config_hash(sim_cfg, cfg)
    if path.exists():
        try:
            with np.load(path) as z:
                if str(z["config_hash"]) == chash:
                    return _shard_entry(task, path, z)
        except Exception:  # corrupt or foreign file: collect it again
            pass
    env = SocialNavEnv(dataclasses.replace(sim_cfg, split=task.split, n_scenes=task.n_scenes), mode="collect")
    rng = np.random.default_rng(episode_seed(cfg, task.split, task.episode_ids[0]))
    policy = BehaviourPolicy(sim_cfg.robot, cfg, rng)
    episodes = [run_episode(env, policy, episode_seed(cfg, task.split, e), e % task.n_scenes,
                            cfg.max_steps, cfg.jpeg_quality) for e in task.episode_ids]
    env.close()
    io.savez(path, **_pack_shard(task, episodes, chash))
    with np.load(path) as z:
        return _shard_entry(task, path, z)


def _shard_entry(task: ShardTask, path: Path, z) -> dict[str, Any]:
    n_steps = z["n_steps"]
    return dict(
        file=f"shards/{path.name}", split=task.split, episodes=int(len(n_steps)),
        frames=int(z["ep_frame_start"][-1]), transitions=int(n_steps.sum()),
        blocked=int(z["blocked"].sum()), sha256=io.sha256_file(path),
        scenes=sorted(set(z["scene"].tolist())), n_steps=n_steps.tolist(),
        n_humans=z["n_humans"].tolist(),
    )


def _worker_init():
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"


def _run_task(args):
    return collect_shard(*args)


def collect(sim_cfg, cfg: CollectConfig, out_dir: str | Path, progress: bool = True) -> list[dict[str, Any]]:
    """Collect every shard (parallel over processes, resumable); returns the shard entries."""
    import multiprocessing as mp

    from tqdm import tqdm

    out_dir = Path(out_dir)
    (out_dir / "shards").mkdir(parents=True, exist_ok=True)
    tasks = plan_shards(cfg)
    keep = {f"shard_{t.index:05d}.npz" for t in tasks}
    for stale in (out_dir / "shards").glob("*.npz"):  # shards of a larger earlier plan
        if stale.name not in keep:
            stale.unlink()
    workers = cfg.workers or os.cpu_count() or 1
    jobs = [(t, sim_cfg, cfg, str(out_dir)) for t in tasks]
    bar = tqdm(total=len(tasks), desc="collect shards", unit="shard", disable=not progress)
    entries: dict[int, dict] = {}
    if workers == 1:
        for t, job in zip(tasks, jobs):
            entries[t.index] = _run_task(job)
            bar.update()
    else:
        ctx = mp.get_context("spawn" if os.name == "nt" else "fork")
        with ctx.Pool(min(workers, len(tasks)), initializer=_worker_init) as pool:
            for t, entry in zip(tasks, pool.imap(_run_task, jobs)):
                entries[t.index] = entry
                bar.update()
    bar.close()
    return [entries[t.index] for t in tasks]


def summarise(entries: list[dict[str, Any]]) -> dict[str, Any]:
    """stats.json (docs/artifacts.md) from the shard entries."""
    transitions = sum(e["transitions"] for e in entries)
    blocked = sum(e["blocked"] for e in entries)
    by_split: dict[str, dict] = {}
    for e in entries:
        s = by_split.setdefault(e["split"], dict(episodes=0, transitions=0, blocked=0, scenes=set()))
        s["episodes"] += e["episodes"]
        s["transitions"] += e["transitions"]
        s["blocked"] += e["blocked"]
        s["scenes"].update(e["scenes"])
    scenes = set().union(*(s["scenes"] for s in by_split.values())) if by_split else set()
    return dict(
        episodes=sum(e["episodes"] for e in entries),
        transitions=transitions,
        blocked_fraction=blocked / max(transitions, 1),
        scenes=len(scenes),
        splits={k: dict(episodes=v["episodes"], transitions=v["transitions"],
                        blocked_fraction=v["blocked"] / max(v["transitions"], 1), scenes=len(v["scenes"]))
                for k, v in by_split.items()},
    )


def read_shard_meta(collect_dir: str | Path) -> list[dict[str, Any]]:
    """Load shards.json, naming the missing file and the stage to run when absent."""
    return io.read_json(Path(collect_dir) / "shards.json", "collect shard index", "collect",
                        fields=("shards",))["shards"]


def decode_jpeg_rgb(jpeg: np.ndarray, frame_offsets: np.ndarray, i: int, where: str = "") -> np.ndarray:
    """Frame i of a shard's concatenated JPEG bytes -> (H, W, 3) uint8 RGB."""
    rgb = io.decode_jpeg(jpeg[frame_offsets[i]:frame_offsets[i + 1]])
    if rgb is None:
        raise io.artifact_error(where, f"frame {i} is not a decodable JPEG", "collect")
    return rgb


def load_episode(shard_path: str | Path, e: int) -> dict[str, np.ndarray]:
    """Episode e of a shard, frames decoded to RGB uint8 (T+1,H,W,3)."""
    z = io.load_npz(shard_path, "collect shard", "collect",
                    keys=("ep_frame_start", "frames_jpeg", "frame_offsets", "n_humans", "robot", "humans", "nominal",
                          "realized", "blocked", "wall_contact", "goal", "scene"))
    s, t = z["ep_frame_start"][e], z["ep_frame_start"][e + 1]
    jpeg, offsets = z["frames_jpeg"], z["frame_offsets"]
    frames = np.stack([decode_jpeg_rgb(jpeg, offsets, i, str(shard_path)) for i in range(s, t)])
    n = int(z["n_humans"][e])
    return dict(frames=frames, robot=z["robot"][s:t], humans=z["humans"][s:t, :n],
                nominal=z["nominal"][s:t - 1], realized=z["realized"][s:t - 1],
                blocked=z["blocked"][s:t - 1], wall_contact=z["wall_contact"][s:t - 1], goal=z["goal"][e],
                scene=str(z["scene"][e]))
