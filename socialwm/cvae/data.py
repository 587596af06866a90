"""CVAE training contexts from the collect shards and the encode cache.

A context is a current frame t of one episode whose next H nominal actions a_t..a_{t+H-1} were
all executed (the target chunk), with the T-1 nominal actions before it as the history. Unlike the
world model's fixed T+H-frame windows, a context may sit at the very start of an episode: its
history is then NaN-padded (the CVAE zero-pads and flags those steps), exactly what the planner
sees in the first T-1 steps of an evaluation episode. Only frame t's frozen tokens are read.
"""
from __future__ import annotations

import numpy as np
import torch

from socialwm.wm.data import Shard


class Contexts:
    """Every (shard, frame t, episode start) with a complete H-step chunk, over a list of shards."""

    def __init__(self, shards: list[Shard], history_len: int, horizon_len: int):
        self.shards, self.n_hist, self.horizon = shards, history_len - 1, horizon_len
        index = []
        for k, s in enumerate(shards):
            for e in range(len(s.ep_frame_start) - 1):
                lo, hi = int(s.ep_frame_start[e]), int(s.ep_frame_start[e + 1])
                if hi - lo < horizon_len + 1:
                    continue
                done = np.concatenate([[0], np.cumsum(s.has_next[lo:hi])])   # executed transitions so far
                starts = np.arange(lo, hi - horizon_len + 1)
                ok = done[starts - lo + horizon_len] - done[starts - lo] == horizon_len
                starts = starts[ok]
                index.append(np.stack([np.full(len(starts), k), starts, np.full(len(starts), lo)], axis=1))
        self.index = np.concatenate(index).astype(np.int64) if index else np.zeros((0, 3), np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def batch(self, rows: np.ndarray, device="cpu") -> dict[str, torch.Tensor]:
        """rows: indices into the context index -> tokens (B, M_c, C) float32 of frame t, a_hist
        (B, T-1, 3) nominal actions before t (NaN before the episode start), chunk (B, H, 3) nominal
        actions from t, realized (B, H, 3) what the robot did, blocked (B, H) bool; physical units."""
        sel = self.index[rows]
        tokens = np.empty((len(sel),) + self.shards[0].tokens.shape[1:], np.float16)
        a_hist = np.full((len(sel), self.n_hist, 3), np.nan, np.float32)
        chunk = np.empty((len(sel), self.horizon, 3), np.float32)
        realized = np.empty_like(chunk)
        blocked = np.empty((len(sel), self.horizon), bool)
        h_off, c_off = np.arange(-self.n_hist, 0), np.arange(self.horizon)
        for k in np.unique(sel[:, 0]):
            mine = np.nonzero(sel[:, 0] == k)[0]
            s, t, lo = self.shards[k], sel[mine, 1], sel[mine, 2]
            order = np.argsort(t)                                          # memmap reads in file order
            tokens[mine[order]] = s.tokens[t[order]]
            frames = t[:, None] + c_off
            chunk[mine], realized[mine], blocked[mine] = s.nominal[frames], s.realized[frames], s.blocked[frames]
            if self.n_hist:
                hist = t[:, None] + h_off
                valid = hist >= lo[:, None]
                a_hist[mine] = np.where(valid[..., None], s.nominal[np.maximum(hist, lo[:, None])], np.nan)
        as_t = lambda x: torch.from_numpy(x).to(device)
        return {"tokens": as_t(tokens.astype(np.float32)), "a_hist": as_t(a_hist), "chunk": as_t(chunk),
                "realized": as_t(realized), "blocked": as_t(blocked)}
