"""The one training loop of every model (world model, CVAE, Diffusion Policy, LeWM); each model
supplies only its loss.

A loss is a callable `loss(batch, generator, step) -> {"loss": scalar tensor, <logged terms>}`:
`batch` is `data.batch(rows, device)` of the split being scored, `generator` a torch.Generator
seeded for the epoch (training) or fixed (validation), `step` the optimiser step (None when
validating). Epoch e's rows, generator and torch seed derive from (cfg.seed, *tag, e), so an
interrupted and resumed run ends exactly where an uninterrupted one does; <out>/checkpoint.pt
(model, optimiser, counters, history, keyed by the run's fingerprint) is written every epoch and
resumed from. AdamW, linear warmup + cosine decay, gradient clipping, a deadline
(max_train_minutes), one history entry per epoch. Under torch.distributed each rank trains on
its share of the rows and the validation sums are all-reduced; rank 0 writes.
"""
from __future__ import annotations

import json
import logging
import math
import time
import zlib
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from socialwm import io
from socialwm.checkpoints import load_training_state, save_training_state
from socialwm.training_config import TrainingConfig

log = logging.getLogger(__name__)
Loss = Callable[..., dict]


def seed_of(*parts) -> int:
    """A 31-bit seed from any JSON-able parts (the run's seed, a tag, an epoch)."""
    return zlib.crc32(json.dumps(parts).encode()) & 0x7FFFFFFF


def lr_factor(step: int, total: int, warmup_frac: float, min_frac: float) -> float:
    """Linear warmup then cosine decay to min_frac of the peak."""
    warm = max(1, int(round(warmup_frac * total)))
    if step < warm:
        return (step + 1) / warm
    progress = min(1.0, (step - warm) / max(1, total - warm))
    return min_frac + (1 - min_frac) * 0.5 * (1 + math.cos(math.pi * progress))


def param_groups(named_parameters, weight_decay: float, lr_mult: float = 1.0,
                 no_decay: tuple[str, ...] = ()) -> list[dict]:
    """AdamW groups of (name, parameter) pairs: weight decay on matrices whose name holds no word of
    `no_decay`, none on the rest; lr_mult scales the group's learning rate."""
    named = list(named_parameters)
    decays = [p.dim() >= 2 and not any(w in n for w in no_decay) for n, p in named]
    groups = [{"params": [p for (_, p), d in zip(named, decays) if d == want], "weight_decay": wd, "lr_mult": lr_mult}
              for want, wd in ((True, weight_decay), (False, 0.0))]
    return [g for g in groups if g["params"]]


@contextmanager
def torch_threads(n: int):
    """Run the block at n torch threads (0 = as set), restored after."""
    before = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _number(v) -> float:
    return float(v.detach()) if torch.is_tensor(v) else float(v)


class Trainer:
    """Train `model` for `epochs` on `train` (len() and .batch(rows, device)), scoring `val` every epoch.

    Seeds are drawn from cfg.seed and tuples of parts: epoch e's rows from (*tag, e), its torch seed
    from (*tag, e, "torch"), the generator handed to the loss from (*tag, e, "sigreg"); the held-out
    rows (`val_rows`, the first cfg.val_windows of a permutation) from val_tag; validation's torch
    seed and generator, the same every epoch, from val_seed. generator_device: where the generators
    live. full_batches: an epoch holds only full batches (BatchNorm, SIGReg statistics)."""

    def __init__(self, name: str, model: nn.Module, train, val, cfg: TrainingConfig, epochs: int, out_dir, device,
                 fingerprint: dict, groups: list[dict], *, tag: tuple, val_tag: tuple, val_seed: tuple,
                 generator_device="cpu", full_batches: bool = False, rank: int = 0, world: int = 1,
                 logger: logging.Logger | None = None):
        self.name, self.model, self.train_data, self.val_data, self.cfg = name, model, train, val, cfg
        self.epochs = epochs
        self.dir, self.device, self.fingerprint, self.rank, self.world = Path(out_dir), device, fingerprint, rank, world
        self.tag, self.val_seed, self.generator_device, self.log = tag, val_seed, generator_device, logger or log
        self.optimizer = torch.optim.AdamW(groups, lr=cfg.lr, betas=(0.9, 0.95), fused=device.type == "cuda")
        per_rank, bs = max(1, (cfg.windows_per_epoch or len(train)) // world), cfg.batch_size
        self.steps_per_epoch = max(1, per_rank // bs if full_batches else math.ceil(per_rank / bs))
        self.windows_per_epoch = world * (self.steps_per_epoch * bs if full_batches else per_rank)
        self.total_steps = self.steps_per_epoch * epochs
        held_out = np.random.default_rng(seed_of(cfg.seed, *val_tag)).permutation(len(val))
        self.val_rows = held_out[:cfg.val_windows or len(val)]
        self.step, self.epoch, self.history, self.truncated = 0, 0, [], False

    @property
    def complete(self) -> bool:
        return self.epoch >= self.epochs or self.truncated

    def generator(self, *parts) -> torch.Generator:
        return torch.Generator(device=self.generator_device).manual_seed(seed_of(self.cfg.seed, *parts))

    def epoch_rows(self, epoch: int) -> np.ndarray:
        """This rank's train rows of `epoch`: a permutation of every row, or a draw of windows_per_epoch."""
        rng = np.random.default_rng(seed_of(self.cfg.seed, *self.tag, epoch))
        n, k = len(self.train_data), self.windows_per_epoch
        if not self.cfg.windows_per_epoch and k <= n:
            rows = rng.permutation(n)[:k]
        else:
            rows = rng.choice(n, size=k, replace=k > n)
        return rows[self.rank::self.world]

    def train_epoch(self, loss: Loss) -> dict:
        cfg, bs = self.cfg, self.cfg.batch_size
        rows = self.epoch_rows(self.epoch)
        generator = self.generator(*self.tag, self.epoch, "sigreg")
        torch.manual_seed(seed_of(cfg.seed, *self.tag, self.epoch, "torch"))
        self.model.train()
        sums: dict[str, float] = {}
        bar = tqdm(range(self.steps_per_epoch), desc=f"{self.name} {self.epoch + 1}/{self.epochs}", leave=False,
                   disable=not (cfg.progress and self.rank == 0))
        for i in bar:
            f = lr_factor(self.step, self.total_steps, cfg.warmup_frac, cfg.min_lr_frac)
            for g in self.optimizer.param_groups:
                g["lr"] = cfg.lr * g["lr_mult"] * f
            out = loss(self.train_data.batch(rows[i * bs:(i + 1) * bs], self.device), generator, self.step)
            self.optimizer.zero_grad(set_to_none=True)
            out["loss"].backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
            self.optimizer.step()
            self.step += 1
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + _number(v)
            if i % 10 == 0:
                bar.set_postfix(loss=f"{sums['loss'] / (i + 1):.4f}", lr=f"{cfg.lr * f:.1e}")
        return {k: v / self.steps_per_epoch for k, v in sums.items()}

    @torch.no_grad()
    def validate(self, loss: Loss) -> dict:
        """Mean terms over the held-out rows, with the same draws every epoch (a loss returning None
        for a batch skips it)."""
        self.model.eval()
        rows, bs = self.val_rows[self.rank::self.world], self.cfg.batch_size
        sums, count = {}, 0
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed_of(self.cfg.seed, *self.val_seed))
            generator = self.generator(*self.val_seed)
            for lo in range(0, len(rows), bs):
                part = rows[lo:lo + bs]
                out = loss(self.val_data.batch(part, self.device), generator, None)
                if out is None:
                    continue
                for k, v in out.items():
                    sums[k] = sums.get(k, 0.0) + _number(v) * len(part)
                count += len(part)
        if self.world > 1:
            keys = sorted(sums)
            t = torch.tensor([sums[k] for k in keys] + [count], dtype=torch.float64, device=self.device)
            dist.all_reduce(t)
            sums, count = dict(zip(keys, t[:-1].tolist())), t[-1].item()
        return {k: v / max(count, 1) for k, v in sums.items()}

    def run(self, loss: Loss, stop_after_epoch: int | None = None) -> list[dict]:
        """Train (resuming from a matching checkpoint) until done, max_train_minutes, or stop_after_epoch
        (a simulated interruption); returns the history."""
        ckpt = self.dir / "checkpoint.pt"
        state = load_training_state(ckpt, self.fingerprint, self.model, self.optimizer, self.device, self.name,
                                    self.log)
        if state is not None:
            self.epoch, self.step, self.history = state
            self.log.info("%s: resumed after epoch %d/%d", self.name, self.epoch, self.epochs)
        minutes = self.cfg.max_train_minutes
        deadline = time.monotonic() + 60 * minutes if minutes > 0 else None
        self.truncated = False
        while self.epoch < self.epochs:
            if deadline is not None and time.monotonic() > deadline:
                self.log.warning("%s: max_train_minutes reached; stopping after epoch %d/%d", self.name, self.epoch,
                                 self.epochs)
                self.truncated = True
                break
            t0 = time.perf_counter()
            train = self.train_epoch(loss)
            val = self.validate(loss)
            self.epoch += 1
            self.history.append({"epoch": self.epoch, "step": self.step, "seconds": round(time.perf_counter() - t0, 2),
                                 "train": train, "val": val})
            self.log.info("%s epoch %d/%d: train %s | val %s  %.0fs", self.name, self.epoch, self.epochs,
                          _terms(train), _terms(val), self.history[-1]["seconds"])
            if self.rank == 0:
                save_training_state(ckpt, self.fingerprint, self.model, self.optimizer, self.epoch, self.step,
                                    self.history)
            if stop_after_epoch is not None and self.epoch >= stop_after_epoch:
                break
        return self.history

    def write_history(self, **extra) -> None:
        """<out>/history.json: `extra`, the epochs, their history and the epoch size (rank 0)."""
        if self.rank == 0:
            io.write_json(self.dir / "history.json", {**extra, "epochs": self.epochs, "history": self.history,
                                                      "truncated": self.truncated,
                                                      "windows_per_epoch": self.windows_per_epoch,
                                                      "steps_per_epoch": self.steps_per_epoch})


def _terms(d: dict) -> str:
    return " ".join(f"{k} {v:.4g}" for k, v in d.items())
