"""Stage 03 training: the shared trunk, then each variant with its realizable-ID head.

Phases (paper section 4.2: "the ID head is randomly initialised on a pretrained trunk and
trained at ten times the trunk's learning rate"):
  pretrain   L_tf + L_ol + L_sig on the projector + predictor (shared by every variant)
  <variant>  from the pretrained trunk, with a fresh ID head (lr x id_lr_mult):
             social_wm: eq. 6, L_id's gradient reaches the trunk;
             latent_wm: eq. 3 only; its ID head is a stop-gradient probe, so the trunk never
             learns from realized actions (the ablation row "Latent WM").
Each phase writes <out>/<phase>/checkpoint.pt every epoch (model, optimiser, schedule, history)
and resumes from it; windows and SIGReg directions of epoch e are drawn from generators seeded
by (seed, phase, e), so an interrupted and resumed run ends exactly where an uninterrupted one
does. Runs under `torchrun` with DDP (windows split across ranks, SIGReg's batch statistics
all-reduced); one process is the default.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time
import zlib
from contextlib import nullcontext
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from socialwm import io
from socialwm.checkpoints import load_training_state, save_training_state
from socialwm.wm.config import TrainWMConfig, WorldModelConfig
from socialwm.wm.data import Windows, cache_shape, open_split
from socialwm.wm.model import WorldModel
from socialwm.wm.sigreg import SIGReg

log = logging.getLogger(__name__)
ID_MODE = {"pretrain": "none", "latent_wm": "probe", "social_wm": "joint"}


def gaussian_nll(target, mean, log_var):
    """Per-element Gaussian negative log-likelihood (constant dropped)."""
    return 0.5 * (log_var + (target - mean).square() * torch.exp(-log_var))


class Objective(nn.Module):
    """L_WM (eq. 6) of a batch of windows; DDP wraps this module so that its forward is the step.

    id_mode: 'none' (pretrain), 'probe' (ID on stop-gradient latents), 'joint' (full eq. 6)."""

    def __init__(self, model: WorldModel, cfg: TrainWMConfig, id_mode: str):
        super().__init__()
        self.model, self.cfg, self.id_mode = model, cfg, id_mode
        self.sigreg = SIGReg(cfg.sigreg_projections, cfg.sigreg_knots, cfg.sigreg_t_max)

    def forward(self, tokens, nominal, realized, generator=None):
        m, cfg = self.model, self.cfg
        T, H = m.cfg.history_len, m.cfg.horizon_len
        z = m.encode(tokens)                                         # (B, W, M, D), W = T + H
        a = m.actions.normalize(nominal)                             # (B, W-1, 3)
        pred = m.predictor(z[:, :T], a[:, :T])                       # z_hat of frames 1..T
        tf = (pred - z[:, 1:T + 1]).float().square().mean()
        # open loop: the last teacher-forced prediction is the first imagined frame
        z_hist, future = torch.cat([z[:, :T], pred[:, -1:]], dim=1), [pred[:, -1:]]
        for k in range(1, H):
            nxt = m.predictor(z_hist[:, -T:], a[:, k:k + T])[:, -1:]
            z_hist, future = torch.cat([z_hist, nxt], dim=1), future + [nxt]
        ol = (torch.cat(future, dim=1) - z[:, T:T + H]).float().square().mean()
        with torch.autocast(z.device.type, enabled=False):
            b, w, mt, d = z.shape
            sig = self.sigreg(z.float().permute(2, 0, 1, 3).reshape(mt, b * w, d), generator)
        with torch.no_grad():  # the copy-the-last-latent baseline of the same targets, for scale
            tf_copy = (z[:, :T] - z[:, 1:T + 1]).float().square().mean()
            ol_copy = (z[:, T - 1:T] - z[:, T:T + H]).float().square().mean()
        out = {"tf": tf, "ol": ol, "sig": sig, "tf_copy": tf_copy, "ol_copy": ol_copy}
        loss = cfg.lambda_tf * tf + cfg.lambda_ol * ol + cfg.lambda_sig * sig
        if self.id_mode != "none":
            target = m.actions.normalize(realized)
            z_in = z.detach() if self.id_mode == "probe" else z
            mean, log_var = m.inverse_normalized(z_in[:, :-1], z_in[:, 1:])
            out["id"] = gaussian_nll(target, mean.float(), log_var.float()).mean()
            out["id_mae"] = (mean.float() - target).abs().mean().detach()
            loss = loss + cfg.lambda_id * out["id"]
            if cfg.lambda_id_imagined > 0:
                # the transitions the planner scores: teacher-forced (real z_t -> predicted z_t+1) and
                # the open-loop chunk (imagined -> imagined), each labelled with the realized action
                ol_z = torch.cat(future, dim=1)                                        # (B, H, M, D)
                src = torch.cat([z[:, :T], z[:, T - 1:T], ol_z[:, :-1]], dim=1)
                dst = torch.cat([pred, ol_z], dim=1)
                if self.id_mode == "probe":
                    src, dst = src.detach(), dst.detach()
                mean_i, log_var_i = m.inverse_normalized(src, dst)
                target_i = torch.cat([target[:, :T], target[:, T - 1:T - 1 + H]], dim=1)
                out["id_imagined"] = gaussian_nll(target_i, mean_i.float(), log_var_i.float()).mean()
                loss = loss + cfg.lambda_id_imagined * out["id_imagined"]
        out["loss"] = loss
        return out


# ------------------------------------------------------------------------------------------
# runtime: device, threads, DDP
# ------------------------------------------------------------------------------------------
def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("train_wm.device: 'cuda' requested but CUDA is not available; use 'auto' or 'cpu'")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and dist.is_available() and dist.is_initialized():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    return torch.device(name)


def init_distributed(device_name: str) -> tuple[int, int]:
    """(rank, world size); starts the process group when launched by torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and not dist.is_initialized():
        use_cuda = torch.cuda.is_available() and device_name != "cpu"
        if use_cuda:
            torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", 0)))
        dist.init_process_group("nccl" if use_cuda else "gloo")
    if dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _seed(*parts) -> int:
    return zlib.crc32(json.dumps(parts).encode()) & 0x7FFFFFFF


def lr_factor(step: int, total: int, warmup_frac: float, min_frac: float) -> float:
    """Linear warmup then cosine decay to min_frac of the peak."""
    warm = max(1, int(round(warmup_frac * total)))
    if step < warm:
        return (step + 1) / warm
    progress = min(1.0, (step - warm) / max(1, total - warm))
    return min_frac + (1 - min_frac) * 0.5 * (1 + math.cos(math.pi * progress))


def param_groups(model: WorldModel, cfg: TrainWMConfig, with_id: bool) -> list[dict]:
    """AdamW groups: weight decay on matrices only; the ID head at lr x id_lr_mult."""
    groups = []
    trunk = [(n, p) for n, p in model.named_parameters() if not n.startswith("inverse_dynamics.")]
    heads = [(n, p) for n, p in model.named_parameters() if n.startswith("inverse_dynamics.")] if with_id else []
    for params, mult in ((trunk, 1.0), (heads, cfg.id_lr_mult)):
        decay = [p for n, p in params if p.dim() >= 2 and "pos" not in n]
        no_decay = [p for n, p in params if not (p.dim() >= 2 and "pos" not in n)]
        groups += [{"params": decay, "weight_decay": cfg.weight_decay, "lr_mult": mult},
                   {"params": no_decay, "weight_decay": 0.0, "lr_mult": mult}]
    return [g for g in groups if g["params"]]


# ------------------------------------------------------------------------------------------
# one phase
# ------------------------------------------------------------------------------------------
class Phase:
    """Train `model` for `epochs` under one objective, checkpointing into `phase_dir`."""

    def __init__(self, name: str, model: WorldModel, train: Windows, val: Windows, cfg: TrainWMConfig,
                 epochs: int, phase_dir: Path, device, rank: int, world: int, fingerprint: dict):
        self.name, self.model, self.train_w, self.val_w, self.cfg = name, model, train, val, cfg
        self.epochs, self.dir, self.device, self.rank, self.world = epochs, Path(phase_dir), device, rank, world
        self.fingerprint = {**fingerprint, "phase": name, "epochs": epochs}
        self.id_mode = ID_MODE[name]
        for p in model.inverse_dynamics.parameters():
            p.requires_grad_(self.id_mode != "none")
        self.objective = Objective(model, cfg, self.id_mode).to(device)
        self.ddp = (nn.parallel.DistributedDataParallel(self.objective, device_ids=[device.index] if device.type == "cuda" else None)
                    if world > 1 else self.objective)
        self.optimizer = torch.optim.AdamW(param_groups(model, cfg, self.id_mode != "none"), lr=cfg.lr,
                                           betas=(0.9, 0.95), fused=device.type == "cuda")
        n_epoch = cfg.windows_per_epoch or len(train)
        self.per_rank = max(1, n_epoch // world)
        self.steps_per_epoch = max(1, math.ceil(self.per_rank / cfg.batch_size))
        self.total_steps = self.steps_per_epoch * epochs
        self.step, self.epoch, self.history = 0, 0, []
        self.autocast = (lambda: torch.autocast("cuda", dtype=torch.bfloat16)) if device.type == "cuda" else nullcontext

    # ---- checkpoint ----
    @property
    def ckpt_path(self) -> Path:
        return self.dir / "checkpoint.pt"

    def save_checkpoint(self) -> None:
        if self.rank != 0:
            return
        save_training_state(self.ckpt_path, self.fingerprint, self.model, self.optimizer, self.epoch, self.step,
                            self.history)

    def try_resume(self) -> bool:
        state = load_training_state(self.ckpt_path, self.fingerprint, self.model, self.optimizer, self.device,
                                    self.name, log)
        if state is None:
            return False
        self.epoch, self.step, self.history = state
        log.info("%s: resumed after epoch %d/%d", self.name, self.epoch, self.epochs)
        return True

    # ---- loops ----
    def set_lr(self) -> float:
        f = lr_factor(self.step, self.total_steps, self.cfg.warmup_frac, self.cfg.min_lr_frac)
        for g in self.optimizer.param_groups:
            g["lr"] = self.cfg.lr * g["lr_mult"] * f
        return self.cfg.lr * f

    def epoch_rows(self, epoch: int) -> np.ndarray:
        rng = np.random.default_rng(_seed(self.cfg.seed, self.name, epoch))
        n = len(self.train_w)
        if self.cfg.windows_per_epoch:
            rows = rng.choice(n, size=self.per_rank * self.world, replace=self.cfg.windows_per_epoch > n)
        else:
            rows = rng.permutation(n)[:self.per_rank * self.world]
        return rows[self.rank::self.world]

    def train_epoch(self, epoch: int) -> dict:
        self.objective.train()
        rows = self.epoch_rows(epoch)
        gen = torch.Generator().manual_seed(_seed(self.cfg.seed, self.name, epoch, "sigreg"))
        torch.manual_seed(_seed(self.cfg.seed, self.name, epoch, "torch"))
        sums: dict[str, float] = {}
        bar = tqdm(range(self.steps_per_epoch), desc=f"{self.name} {epoch + 1}/{self.epochs}", leave=False,
                   disable=not (self.cfg.progress and self.rank == 0))
        for i in bar:
            lr = self.set_lr()
            batch = self.train_w.batch(rows[i * self.cfg.batch_size:(i + 1) * self.cfg.batch_size], self.device)
            with self.autocast():
                out = self.ddp(batch["tokens"], batch["nominal"], batch["realized"], gen)
            self.optimizer.zero_grad(set_to_none=True)
            out["loss"].backward()
            if self.cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(self.model.parameters(), self.cfg.grad_clip)
            self.optimizer.step()
            self.step += 1
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            if i % 10 == 0:
                bar.set_postfix(loss=f"{sums['loss'] / (i + 1):.3f}", ol=f"{sums['ol'] / (i + 1):.4f}", lr=f"{lr:.1e}")
        return {k: v / self.steps_per_epoch for k, v in sums.items()}

    @torch.no_grad()
    def validate(self) -> dict:
        self.objective.eval()
        n = len(self.val_w)
        rows = np.random.default_rng(_seed(self.cfg.seed, "val")).permutation(n)[:self.cfg.val_windows or n]
        rows = rows[self.rank::self.world]
        gen = torch.Generator().manual_seed(_seed(self.cfg.seed, "val", "sigreg"))
        sums, count = {}, 0
        for lo in range(0, len(rows), self.cfg.batch_size):
            part = rows[lo:lo + self.cfg.batch_size]
            batch = self.val_w.batch(part, self.device)
            with self.autocast():
                out = self.objective(batch["tokens"], batch["nominal"], batch["realized"], gen)
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + float(v) * len(part)
            count += len(part)
        if self.world > 1:
            keys = sorted(sums)
            t = torch.tensor([sums[k] for k in keys] + [count], dtype=torch.float64, device=self.device)
            dist.all_reduce(t)
            sums, count = dict(zip(keys, t[:-1].tolist())), t[-1].item()
        return {k: v / max(count, 1) for k, v in sums.items()}

    def run(self, deadline: float | None, stop_after_epoch: int | None = None) -> list[dict]:
        """Train (resuming if a matching checkpoint exists) until done, the deadline, or stop_after_epoch."""
        self.truncated = False
        self.try_resume()
        while self.epoch < self.epochs:
            if deadline is not None and time.monotonic() > deadline:
                log.warning("%s: max_train_minutes reached; stopping after epoch %d/%d", self.name, self.epoch, self.epochs)
                self.truncated = True
                break
            t0 = time.perf_counter()
            train = self.train_epoch(self.epoch)
            val = self.validate()
            self.epoch += 1
            self.history.append({"epoch": self.epoch, "step": self.step, "seconds": round(time.perf_counter() - t0, 2), "train": train, "val": val})
            log.info("%s epoch %d/%d: train loss %.4f (tf %.4f ol %.4f sig %.3f%s) | val loss %.4f (tf %.4f / copy %.4f, "
                     "ol %.4f / copy %.4f%s) %.0fs",
                     self.name, self.epoch, self.epochs, train["loss"], train["tf"], train["ol"], train["sig"],
                     f" id {train['id']:.3f} mae {train['id_mae']:.3f}" if "id" in train else "",
                     val["loss"], val["tf"], val["tf_copy"], val["ol"], val["ol_copy"],
                     f" id {val['id']:.3f} mae {val['id_mae']:.3f}" if "id" in val else "", self.history[-1]["seconds"])
            self.save_checkpoint()
            if stop_after_epoch is not None and self.epoch >= stop_after_epoch:
                break  # used by tests to simulate an interruption
        return self.history


# ------------------------------------------------------------------------------------------
# the stage's entry point
# ------------------------------------------------------------------------------------------
def train_world_models(collect_dir, cache_dir, out_dir, wm_cfg: WorldModelConfig, cfg: TrainWMConfig,
                       action_low, action_high, stop_after_epoch: int | None = None) -> dict[str, dict]:
    """Train the shared trunk and every variant in cfg.variants.

    Writes out_dir/pretrain/{checkpoint.pt, model.pt, history.json} and
    out_dir/<variant>/{checkpoint.pt, model.pt, history.json}. Returns {phase: {"history", "model_path"}}.
    stop_after_epoch: stop each phase after that many epochs (simulates an interruption)."""
    out_dir = Path(out_dir)
    rank, world = init_distributed(cfg.device)
    if rank != 0:
        log.setLevel(logging.WARNING)  # one rank reports progress
    device = resolve_device(cfg.device)
    threads_before = torch.get_num_threads()
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    try:
        train_shards = open_split(collect_dir, cache_dir, "train")
        val_shards = open_split(collect_dir, cache_dir, "val")
        window = wm_cfg.history_len + wm_cfg.horizon_len
        train_w, val_w = Windows(train_shards, window), Windows(val_shards, window)
        if len(train_w) == 0 or len(val_w) == 0:
            raise ValueError(f"no {window}-frame windows (T={wm_cfg.history_len} + H={wm_cfg.horizon_len}) in the "
                             f"{'train' if len(train_w) == 0 else 'val'} episodes; lower world_model.history_len / "
                             f"horizon_len or collect longer episodes")
        m_c, c = cache_shape(train_shards)
        log.info("train_wm: %d train / %d val windows of %d frames, tokens %d x %d -> %d x %d, device %s, %d rank(s)",
                 len(train_w), len(val_w), window, m_c, c, wm_cfg.tokens, wm_cfg.dim, device, world)
        fingerprint = {"world_model": asdict(wm_cfg), "train": {k: v for k, v in asdict(cfg).items()
                                                                if k not in ("progress", "max_train_minutes", "num_threads", "variants")},
                       "token_shape": [m_c, c], "windows": [len(train_w), len(val_w)], "world": world,
                       "action_bounds": [list(action_low), list(action_high)]}

        def fresh_model() -> WorldModel:
            torch.manual_seed(cfg.seed)
            return WorldModel(wm_cfg, c, m_c, action_low, action_high).to(device)

        results = {}
        phases = (["pretrain"] if cfg.pretrain_epochs > 0 else []) + list(cfg.variants)
        start = time.monotonic()
        trunk_state = None
        for name in phases:
            model = fresh_model()
            if trunk_state is not None:  # the pretrained trunk; the ID head stays at its random init
                model.load_state_dict({k: v for k, v in trunk_state.items() if not k.startswith("inverse_dynamics.")},
                                      strict=False)
            epochs = cfg.pretrain_epochs if name == "pretrain" else cfg.joint_epochs
            phase_start = time.monotonic() if name != "pretrain" else start
            deadline = phase_start + 60 * cfg.max_train_minutes if cfg.max_train_minutes > 0 else None
            phase = Phase(name, model, train_w, val_w, cfg, epochs, out_dir / name, device, rank, world,
                          {**fingerprint, "trunk": _state_digest(trunk_state)})
            history = phase.run(deadline, stop_after_epoch)
            done = phase.epoch >= epochs or phase.truncated
            model_path = out_dir / name / "model.pt"
            if rank == 0:
                io.write_json(out_dir / name / "history.json", {"phase": name, "epochs": epochs, "history": history,
                                                                "truncated": phase.truncated,
                                                                "windows_per_epoch": phase.per_rank * world,
                                                                "steps_per_epoch": phase.steps_per_epoch})
                if done:
                    model.save(model_path, variant=name, epochs=phase.epoch)
            results[name] = {"history": history, "model_path": model_path, "complete": bool(done),
                             "truncated": phase.truncated}
            if not done:
                break
            if name == "pretrain":
                trunk_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        return results
    finally:
        torch.set_num_threads(threads_before)


def _state_digest(state) -> str | None:
    """A short fingerprint of the trunk a variant starts from (so a retrained trunk restarts variants)."""
    if state is None:
        return None
    h = zlib.crc32(b"")
    for k in sorted(state):
        h = zlib.crc32(state[k].detach().cpu().float().numpy().tobytes(), h)
    return f"{h:08x}"
