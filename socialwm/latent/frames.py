"""The collected frames as one catalog with global frame ids, and the LeWM training windows.

A global frame id numbers every frame of every collect shard, shards in `shards.json` order
(train and val alike), so one integer names a frame for every representation: the encode cache
(mapped by its manifest's `source` shard names), the LeWM encoders and DINOv2 (decoded from the
shard's JPEG bytes). Per-frame labels (robot pose, actions, has_next) and per-episode facts
(split, scene, frame range) stay in RAM; pixels are decoded only for the frames asked for.
`wm.data.open_split` is not reused: it needs the cache's memmaps and carries neither the JPEG
bytes nor the scene ids that this ablation needs.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from socialwm import io

LABELS = ("robot", "nominal", "realized", "has_next", "ep_frame_start", "scene")


@dataclass
class FrameTable:
    """Every collected frame. Per frame (F,): robot poses (F, 3) x, y [m], yaw [rad]; nominal /
    realized actions (F, 3) issued at that frame (zeros at an episode's last frame); has_next.
    Per episode (E,): shard index, [lo, hi) global frame range, split ('train' / 'val'), scene id."""

    collect_dir: Path
    files: list[str]               # collect shard files (relative to collect_dir), shards.json order
    shard_start: np.ndarray        # (S+1,) global id of each shard's first frame
    robot: np.ndarray
    nominal: np.ndarray
    realized: np.ndarray
    has_next: np.ndarray
    ep_shard: np.ndarray
    ep_lo: np.ndarray
    ep_hi: np.ndarray
    ep_split: np.ndarray
    ep_scene: np.ndarray

    def __post_init__(self):
        self._jpeg_cache: tuple[int, np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return int(self.shard_start[-1])

    def episodes(self, split: str) -> np.ndarray:
        """Indices of the episodes of `split`."""
        return np.nonzero(self.ep_split == split)[0]

    def locate(self, ids) -> tuple[np.ndarray, np.ndarray]:
        """Global frame ids -> (shard index, local frame index)."""
        ids = np.asarray(ids, dtype=np.int64)
        shard = np.searchsorted(self.shard_start, ids, side="right") - 1
        return shard, ids - self.shard_start[shard]

    def _jpeg(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        if self._jpeg_cache is None or self._jpeg_cache[0] != k:
            z = io.load_npz(self.collect_dir / self.files[k], "collect shard", "collect",
                            keys=("frames_jpeg", "frame_offsets"))
            self._jpeg_cache = (k, z["frames_jpeg"], z["frame_offsets"].astype(np.int64))
        return self._jpeg_cache[1], self._jpeg_cache[2]

    def decode(self, ids, size: int | None = None) -> np.ndarray:
        """Global frame ids (n,) -> uint8 RGB (n, H, W, 3), resized to size x size (area
        interpolation) when size is given. Frames are decoded shard by shard."""
        import cv2

        from socialwm.collect import decode_jpeg_rgb

        ids = np.asarray(ids, dtype=np.int64)
        shard, local = self.locate(ids)
        out = None
        for k in np.unique(shard):
            jpeg, offsets = self._jpeg(int(k))
            where = str(self.collect_dir / self.files[k])
            for n in np.nonzero(shard == k)[0]:
                img = decode_jpeg_rgb(jpeg, offsets, int(local[n]), where)
                if size is not None and img.shape[:2] != (size, size):
                    img = cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)
                if out is None:
                    out = np.empty((len(ids),) + img.shape, np.uint8)
                out[n] = img
        return out if out is not None else np.zeros((0, size or 0, size or 0, 3), np.uint8)


def load_frame_table(collect_dir) -> FrameTable:
    """Read shards.json and every shard's labels (not its pixels) into a FrameTable."""
    collect_dir = Path(collect_dir)
    index_path = collect_dir / "shards.json"
    entries = io.read_json(index_path, "collect shard index", "collect", fields=("shards",))["shards"]
    try:
        files, splits = [e["file"] for e in entries], [e["split"] for e in entries]
    except (KeyError, TypeError) as err:
        raise io.artifact_error(index_path, f"collect index in another format (a shard lacks {err})",
                                "collect") from None
    cols = {k: [] for k in ("robot", "nominal", "realized", "has_next")}
    ep = {k: [] for k in ("shard", "lo", "hi", "split", "scene")}
    starts = [0]
    for k, (file, split) in enumerate(zip(files, splits)):
        arr = io.load_npz(collect_dir / file, "collect shard", "collect", keys=LABELS)
        for name in cols:
            cols[name].append(arr[name])
        efs = arr["ep_frame_start"].astype(np.int64) + starts[-1]
        ep["shard"].append(np.full(len(efs) - 1, k))
        ep["lo"].append(efs[:-1])
        ep["hi"].append(efs[1:])
        ep["split"].append(np.array([split] * (len(efs) - 1)))
        ep["scene"].append(arr["scene"].astype(str))
        starts.append(starts[-1] + len(arr["robot"]))
    return FrameTable(collect_dir=collect_dir, files=files, shard_start=np.array(starts, np.int64),
                      robot=np.concatenate(cols["robot"]).astype(np.float64),
                      nominal=np.concatenate(cols["nominal"]).astype(np.float32),
                      realized=np.concatenate(cols["realized"]).astype(np.float32),
                      has_next=np.concatenate(cols["has_next"]).astype(bool),
                      ep_shard=np.concatenate(ep["shard"]), ep_lo=np.concatenate(ep["lo"]),
                      ep_hi=np.concatenate(ep["hi"]), ep_split=np.concatenate(ep["split"]),
                      ep_scene=np.concatenate(ep["scene"]))


class PixelWindows:
    """LeWM training windows: W = history_len + 1 consecutive frames of one episode.

    The frames of `episodes` are decoded once into RAM at size x size (uint8); `batch(rows)` gives
    pixels (B, W, S, S, 3) uint8 and the actions (B, W-1, 3) issued at the first W-1 frames."""

    def __init__(self, table: FrameTable, episodes: np.ndarray, size: int, window: int, action: str = "nominal"):
        self.window, self.size = window, size
        ids = np.concatenate([np.arange(table.ep_lo[e], table.ep_hi[e]) for e in episodes]) if len(episodes) \
            else np.zeros(0, np.int64)
        self.frames = table.decode(ids, size) if len(ids) else np.zeros((0, size, size, 3), np.uint8)
        self.actions = (table.nominal if action == "nominal" else table.realized)[ids]
        has_next = table.has_next[ids]
        starts, pos = [], 0
        for e in episodes:
            n = int(table.ep_hi[e] - table.ep_lo[e])
            for s in range(n - window + 1):
                if has_next[pos + s:pos + s + window - 1].all():
                    starts.append(pos + s)
            pos += n
        self.starts = np.asarray(starts, np.int64)

    def __len__(self) -> int:
        return len(self.starts)

    def batch(self, rows: np.ndarray, device="cpu") -> tuple[torch.Tensor, torch.Tensor]:
        frames = self.starts[rows][:, None] + np.arange(self.window)
        return (torch.from_numpy(self.frames[frames]).to(device),
                torch.from_numpy(self.actions[frames[:, :-1]]).to(device))
