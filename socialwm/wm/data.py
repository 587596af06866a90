"""Training windows and held-out transitions from the collect shards and the encode cache.

A window is W = T + H consecutive frames of one episode (never crossing an episode boundary):
frames 0..T-1 are the context, the T+H-1 nominal / realized actions between its frames drive
the one-step and open-loop losses and the ID loss. Per-frame labels (nominal, realized,
blocked, has_next, humans) stay in RAM; the frozen tokens are read from the cache's memmaps
only for the frames a batch needs.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.collect import read_shard_meta
from socialwm.encode_cache import load_cache

LABELS = ("robot", "nominal", "realized", "blocked", "has_next")


@dataclass
class Shard:
    file: str
    tokens: np.ndarray            # (F, M_c, C) float16 memmap
    nominal: np.ndarray           # (F, 3) float32
    realized: np.ndarray          # (F, 3) float32
    blocked: np.ndarray           # (F,) bool
    has_next: np.ndarray          # (F,) bool
    robot: np.ndarray             # (F, 3) float32
    humans: np.ndarray | None     # (F, N, 2) float32 NaN-padded (diagnostic subsets only)
    ep_frame_start: np.ndarray    # (E+1,)
    episode_id: np.ndarray        # (E,)
    n_humans: np.ndarray          # (E,)


def open_split(collect_dir, cache_dir, split: str, with_humans: bool = False) -> list[Shard]:
    """The shards of `split` ('train' / 'val'), labels loaded and tokens memory-mapped."""
    collect_dir, cache_dir = Path(collect_dir), Path(cache_dir)
    index_path = collect_dir / "shards.json"
    entries = read_shard_meta(collect_dir)
    cache = load_cache(cache_dir)
    by_source = {s["source"]: k for k, s in enumerate(cache.manifest["shards"])}
    shards = []
    for entry in entries:
        if entry.get("split") != split:
            continue
        if entry["file"] not in by_source:
            problem = f"no cached tokens for collect shard '{entry['file']}'"
            raise io.artifact_error(cache_dir / "manifest.json", problem, "encode_cache", missing=True)
        path = collect_dir / entry["file"]
        keys = LABELS + ("ep_frame_start", "episode_id", "n_humans") + (("humans",) if with_humans else ())
        arrays = io.load_npz(path, "collect shard", "collect", keys=keys)
        humans = arrays["humans"].astype(np.float32) if with_humans else None
        tokens = cache.tokens[by_source[entry["file"]]]
        if len(tokens) != len(arrays["nominal"]):
            raise io.artifact_error(cache_dir / "manifest.json", f"cache shard for '{entry['file']}' has {len(tokens)} "
                                    f"frames, the collect shard {len(arrays['nominal'])}", "encode_cache")
        shards.append(Shard(file=entry["file"], tokens=tokens, humans=humans,
                            nominal=arrays["nominal"].astype(np.float32),
                            realized=arrays["realized"].astype(np.float32),
                            blocked=arrays["blocked"].astype(bool), has_next=arrays["has_next"].astype(bool),
                            robot=arrays["robot"].astype(np.float32),
                            ep_frame_start=arrays["ep_frame_start"].astype(np.int64),
                            episode_id=arrays["episode_id"], n_humans=arrays["n_humans"]))
    if not shards:
        raise io.artifact_error(index_path, f"no '{split}' shards", "collect", missing=True)
    return shards


def cache_shape(shards: list[Shard]) -> tuple[int, int]:
    """(M_c, C) of the cached tokens."""
    return tuple(shards[0].tokens.shape[1:])


class Windows:
    """Every start frame of a W-frame window inside one episode, over a list of shards."""

    def __init__(self, shards: list[Shard], window: int):
        self.shards, self.window = shards, window
        index = []
        for k, s in enumerate(shards):
            for e in range(len(s.ep_frame_start) - 1):
                lo, hi = int(s.ep_frame_start[e]), int(s.ep_frame_start[e + 1])
                starts = np.arange(lo, hi - window + 1)
                # all W-1 transitions of a window must have a next frame (robust to truncated episodes)
                ok = [bool(s.has_next[st:st + window - 1].all()) for st in starts]
                starts = starts[np.asarray(ok, bool)] if len(starts) else starts
                index.append(np.stack([np.full(len(starts), k), starts], axis=1))
        self.index = np.concatenate(index).astype(np.int64) if index else np.zeros((0, 2), np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, rows: np.ndarray, device="cpu") -> dict[str, torch.Tensor]:
        """rows: indices into the window index -> tokens (B, W, M_c, C) float32, nominal / realized
        (B, W-1, 3) float32, blocked (B, W-1) bool."""
        sel = self.index[rows]
        offsets = np.arange(self.window)
        tokens = np.empty((len(sel), self.window) + self.shards[0].tokens.shape[1:], np.float16)
        nominal = np.empty((len(sel), self.window - 1, 3), np.float32)
        realized = np.empty_like(nominal)
        blocked = np.empty((len(sel), self.window - 1), bool)
        for k in np.unique(sel[:, 0]):
            mine = np.nonzero(sel[:, 0] == k)[0]
            s = self.shards[k]
            frames = sel[mine, 1][:, None] + offsets                      # (b, W)
            order = np.argsort(frames[:, 0])                              # memmap reads in file order
            tokens[mine[order]] = s.tokens[frames[order].ravel()].reshape((len(mine), self.window) + tokens.shape[2:])
            nominal[mine] = s.nominal[frames[:, :-1]]
            realized[mine] = s.realized[frames[:, :-1]]
            blocked[mine] = s.blocked[frames[:, :-1]]
        as_t = lambda x: torch.from_numpy(x).to(device)
        return {"tokens": as_t(tokens.astype(np.float32)), "nominal": as_t(nominal), "realized": as_t(realized),
                "blocked": as_t(blocked)}
