"""Training of the Diffusion Policy proposer on the latents of the frozen social_wm world model.

The CVAE's setting (socialwm.cvae.train): the same contexts (socialwm.cvae.data.Contexts: frame t,
its T-1 past nominal actions, its next H nominal actions), the same frozen world model turning the
cached tokens into z_t, the same held-out rows, and one run of `socialwm.training.Trainer` (a
checkpoint every epoch, resumed when it matches the run's settings and world model). The loss is
the denoising MSE (`DiffusionPolicy.forward`). When done: <out>/model.pt, history.json, and the
held-out evaluation (`evaluate`) in summary.json.
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.cvae.data import Contexts
from socialwm.cvae.train import _mean_pairwise, fit_on_frozen_latents, frozen_latents
from socialwm.diffusion.config import DiffusionConfig, TrainDiffusionConfig
from socialwm.diffusion.model import DiffusionPolicy
from socialwm.kinematics import integrate_chunk
from socialwm.training import Trainer, param_groups, seed_of
from socialwm.wm.model import WorldModel

log = logging.getLogger(__name__)
N_EXAMPLES = 6          # val contexts kept for a report's sample figure
LATENCY_REPEATS = 20    # timed sample() calls of one context x k candidates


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
    gen = torch.Generator(device=device).manual_seed(seed_of(seed, "diffusion", "eval"))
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
def train_diffusion(collect_dir, cache_dir, wm_path, out_dir, diff_cfg: DiffusionConfig,
                    train_cfg: TrainDiffusionConfig, action_bounds=None, stop_after_epoch: int | None = None,
                    progress: bool | None = None, log: logging.Logger | None = None) -> dict:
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
        trainer = Trainer("train_diffusion", model, train_c, val_c, cfg, cfg.epochs, out_dir, device, fingerprint,
                          param_groups(model.named_parameters(), cfg.weight_decay), tag=("diffusion",),
                          val_tag=("cvae", "val"), val_seed=("diffusion", "val"), generator_device=device,
                          logger=logger)

        def loss(batch, generator, step):  # training noise from torch's seeded stream, held-out noise fixed
            return model(frozen_latents(wm, batch), batch["a_hist"], batch["chunk"],
                         generator=None if step is not None else generator)

        return model, trainer, loss

    def finish(result, model, wm, train_c, val_c, trainer, device):
        ev, result["examples"] = evaluate(model, wm, val_c, trainer.val_rows, cfg.eval_k, cfg.batch_size, cfg.seed,
                                          device)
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
