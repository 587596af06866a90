"""Training of the Diffusion Policy proposer on the latents of the frozen social_wm world model.

The CVAE's setting (socialwm.cvae.train): the same contexts (socialwm.cvae.data.Contexts: frame t,
its T-1 past nominal actions, its next H nominal actions), the same frozen world model turning the
cached tokens into z_t, the same held-out rows, AdamW under linear warmup + cosine decay, and the
CVAE's Trainer for the checkpoint (<out>/checkpoint.pt every epoch, resumed when it matches the
run's settings and world model; epoch e's contexts and noise drawn from generators seeded by
(seed, e), so an interrupted and resumed run ends exactly where an uninterrupted one does). The loss
is the denoising MSE (`DiffusionPolicy.forward`). When done: <out>/model.pt, history.json, and the
held-out evaluation (`evaluate`) in summary.json.
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from socialwm import io
from socialwm.cvae.data import Contexts
from socialwm.cvae.train import Trainer, _mean_pairwise, fit_on_frozen_latents
from socialwm.diffusion.config import DiffusionConfig, TrainDiffusionConfig
from socialwm.diffusion.model import DiffusionPolicy
from socialwm.kinematics import integrate_chunk
from socialwm.wm.model import WorldModel
from socialwm.wm.train import _seed, lr_factor

log = logging.getLogger(__name__)
N_EXAMPLES = 6          # val contexts kept for a report's sample figure
LATENCY_REPEATS = 20    # timed sample() calls of one context x k candidates


class DiffusionTrainer(Trainer):
    """The CVAE's Trainer (optimiser, schedule, checkpoint, resume, val rows) with the denoising loss;
    epoch lines go to `logger` (default: this module's)."""

    def __init__(self, *args, logger: logging.Logger | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self.log = logger or log

    def _step_out(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        return self.model(self.encode(batch), batch["a_hist"], batch["chunk"], generator=generator)

    def train_epoch(self, epoch: int) -> dict:
        self.model.train()
        cfg, n = self.cfg, len(self.train_c)
        rng = np.random.default_rng(_seed(cfg.seed, "diffusion", epoch))
        rows = rng.choice(n, self.per_epoch, replace=self.per_epoch > n) if cfg.windows_per_epoch else rng.permutation(n)
        torch.manual_seed(_seed(cfg.seed, "diffusion", epoch, "torch"))
        sums: dict[str, float] = {}
        bar = tqdm(range(self.steps_per_epoch), desc=f"diffusion {epoch + 1}/{cfg.epochs}", leave=False,
                   disable=not cfg.progress)
        for i in bar:
            f = lr_factor(self.step, self.total_steps, cfg.warmup_frac, cfg.min_lr_frac)
            for g in self.optimizer.param_groups:
                g["lr"] = cfg.lr * f
            out = self._step_out(self.train_c.batch(rows[i * cfg.batch_size:(i + 1) * cfg.batch_size], self.device))
            self.optimizer.zero_grad(set_to_none=True)
            out["loss"].backward()
            if cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip)
            self.optimizer.step()
            self.step += 1
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + float(v.detach())
            if i % 20 == 0:
                bar.set_postfix(mse=f"{sums['loss'] / (i + 1):.4f}", lr=f"{cfg.lr * f:.1e}")
        return {k: v / self.steps_per_epoch for k, v in sums.items()}

    @torch.no_grad()
    def validate(self) -> dict:
        """Held-out denoising loss with fixed noise and timesteps (the same draws every epoch)."""
        self.model.eval()
        gen = torch.Generator(device=self.device).manual_seed(_seed(self.cfg.seed, "diffusion", "val"))
        sums, count = {}, 0
        for lo in range(0, len(self.val_rows), self.cfg.batch_size):
            part = self.val_rows[lo:lo + self.cfg.batch_size]
            out = self._step_out(self.val_c.batch(part, self.device), gen)
            for k, v in out.items():
                sums[k] = sums.get(k, 0.0) + float(v) * len(part)
            count += len(part)
        return {k: v / max(count, 1) for k, v in sums.items()}

    def run(self, deadline: float | None, stop_after_epoch: int | None = None) -> list[dict]:
        self.try_resume()
        while self.epoch < self.cfg.epochs:
            if deadline is not None and time.monotonic() > deadline:
                self.log.warning("train_diffusion: max_train_minutes reached; stopping after epoch %d/%d",
                            self.epoch, self.cfg.epochs)
                self.truncated = True
                break
            t0 = time.perf_counter()
            train = self.train_epoch(self.epoch)
            val = self.validate()
            self.epoch += 1
            self.history.append({"epoch": self.epoch, "step": self.step, "seconds": round(time.perf_counter() - t0, 2),
                                 "train": train, "val": val})
            self.log.info("diffusion epoch %d/%d: train mse %.4f x0-l1 %.4f | val mse %.4f x0-l1 %.4f  %.0fs",
                     self.epoch, self.cfg.epochs, train["loss"], train["x0_l1"], val["loss"], val["x0_l1"],
                     self.history[-1]["seconds"])
            self.save_checkpoint()
            if stop_after_epoch is not None and self.epoch >= stop_after_epoch:
                break  # used by tests to simulate an interruption
        return self.history


# ------------------------------------------------------------------------------------------
# held-out evaluation
# ------------------------------------------------------------------------------------------
@torch.no_grad()
def evaluate(model: DiffusionPolicy, wm: WorldModel, contexts: Contexts, rows: np.ndarray, k: int, batch_size: int,
             seed: int, device) -> tuple[dict, dict]:
    """Held-out numbers of the proposer on contexts[rows] -> (numbers, examples); the CVAE's
    proposal numbers (socialwm.cvae.train.evaluate) under the same names.

    k DDIM samples per context, in normalised action units: mean pairwise L2 between the k chunks
    (diversity), mean and best-of-k per-element L1 to the recorded chunk; integrated into robot-frame
    xy trajectories: minADE / minFDE over the k [m] and the mean pairwise distance of their end points
    [m]. sample_latency_ms: median wall time of one sample() call for one context x k candidates (a
    planning step's proposal). examples: the first N_EXAMPLES contexts' recorded / realized chunks and k samples."""
    model.eval()
    gen = torch.Generator(device=device).manual_seed(_seed(seed, "diffusion", "eval"))
    acc: dict[str, torch.Tensor] = {}
    n, examples, first = 0, {}, None

    def add(name, value):
        acc[name] = acc.get(name, 0.0) + value.double().sum(0)

    for lo in range(0, len(rows), batch_size):
        batch = contexts.batch(rows[lo:lo + batch_size], device)
        z = wm.encode(batch["tokens"]).float()
        a_hist, chunk = batch["a_hist"], batch["chunk"]
        samples = model.sample(z, a_hist, k, generator=gen)                                       # (B, k, H, 3)
        s_norm, target = model.actions.normalize(samples), model.actions.normalize(chunk)
        l1 = (s_norm - target[:, None]).abs().mean(dim=(2, 3))                                    # (B, k)
        add("sample_l1", l1.mean(1))
        add("best_l1", l1.min(1).values)
        add("pairwise_l2", _mean_pairwise(s_norm.flatten(2)))
        xy_s = integrate_chunk(samples.cpu())[..., 1:, :2]                                      # (B, k, H, 2)
        xy_d = integrate_chunk(chunk.cpu())[..., 1:, :2]                                        # (B, H, 2)
        dist = (xy_s - xy_d[:, None]).norm(dim=-1)                                              # (B, k, H)
        add("min_ade", dist.mean(-1).min(1).values)
        add("min_fde", dist[..., -1].min(1).values)
        add("endpoint_spread", _mean_pairwise(xy_s[:, :, -1]))
        if not examples:
            m = min(N_EXAMPLES, len(chunk))
            examples = {"chunk": chunk[:m].cpu().numpy(), "realized": batch["realized"][:m].cpu().numpy(),
                        "blocked": batch["blocked"][:m].cpu().numpy(), "samples": samples[:m].cpu().numpy(),
                        "a_hist": a_hist[:m].cpu().numpy()}
            first = z[:1], a_hist[:1]
        n += len(chunk)
    mean_of = {key: float(v / max(n, 1)) for key, v in acc.items()}
    latency_ms = float("nan")
    if first is not None:
        times = []
        for _ in range(LATENCY_REPEATS + 1):
            t0 = time.perf_counter()
            model.sample(*first, k)
            if torch.device(device).type == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
        latency_ms = 1000 * float(np.median(times[1:]))                                         # the first one warms up
    numbers = {"n_contexts": n, "k": k, "inference_steps": model.cfg.inference_steps,
               "diversity_pairwise_l2": mean_of.get("pairwise_l2"), "sample_l1": mean_of.get("sample_l1"),
               "best_of_k_l1": mean_of.get("best_l1"), "min_ade_m": mean_of.get("min_ade"),
               "min_fde_m": mean_of.get("min_fde"), "endpoint_spread_m": mean_of.get("endpoint_spread"),
               "sample_latency_ms": latency_ms}
    return numbers, examples


# ------------------------------------------------------------------------------------------
# the entry point (a stage calls it)
# ------------------------------------------------------------------------------------------
def train_diffusion(collect_dir, cache_dir, wm_path, out_dir, diff_cfg: DiffusionConfig, train_cfg: TrainDiffusionConfig,
                    action_bounds=None, stop_after_epoch: int | None = None, progress: bool | None = None,
                    log: logging.Logger | None = None) -> dict:
    """Train the Diffusion Policy proposer on the frozen world model at `wm_path`, then evaluate it on the val split.

    T (history) and H (chunk length) are the world model's history_len / horizon_len. action_bounds:
    optional ((fwd_min, -lat_max, -yaw_max), (fwd_max, lat_max, yaw_max)) that the world model's must
    match. Writes out_dir/{checkpoint.pt, history.json, model.pt, summary.json}. Returns {"history",
    "complete", "truncated", "model_path", "evaluation" (see `evaluate`; None when incomplete),
    "examples", "n_train_contexts", "n_val_contexts", "parameters", "train_s"}.
    stop_after_epoch: stop after that many epochs (simulates an interruption). progress: overrides
    train_cfg.progress when given; log: the logger of the run's lines (default: this module's)."""
    out_dir, cfg = Path(out_dir), train_cfg if progress is None else replace(train_cfg, progress=progress)
    logger = log or logging.getLogger(__name__)

    def build(wm, train_c, val_c, device, fingerprint):
        T, H = wm.cfg.history_len, wm.cfg.horizon_len
        model = DiffusionPolicy(diff_cfg, wm.cfg.tokens, wm.cfg.dim, T, H, wm.actions.low.tolist(),
                                wm.actions.high.tolist()).to(device)
        return model, DiffusionTrainer(model, wm, train_c, val_c, cfg, out_dir, device, fingerprint, logger=logger)

    def finish(result, model, wm, train_c, val_c, trainer, device):
        ev, result["examples"] = evaluate(model, wm, val_c, trainer.val_rows, cfg.eval_k, cfg.batch_size, cfg.seed, device)
        result["evaluation"] = ev
        history = result["history"]
        last = history[-1]["val"] if history else {}
        io.write_json(out_dir / "summary.json", {
            **ev, "val_mse": last.get("loss"), "val_x0_l1": last.get("x0_l1"), "epochs": len(history),
            "truncated": trainer.truncated, "parameters": result["parameters"], "n_train_contexts": len(train_c),
            "n_val_contexts": len(val_c), "history_len": wm.cfg.history_len, "horizon_len": wm.cfg.horizon_len,
            "train_s": result["train_s"], "device": str(device), "world_model": str(wm_path)})

    return fit_on_frozen_latents("diffusion", collect_dir, cache_dir, wm_path, out_dir, diff_cfg, cfg, build, finish,
                                 action_bounds, stop_after_epoch, logger)
