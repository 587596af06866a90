"""Stage 04 training: the CVAE proposer on the latents of the frozen social_wm world model.

The world model is loaded from its checkpoint and stays frozen (eval mode, no gradient): it turns
the current frame's cached encoder tokens into z_t, the CVAE learns p(a_{t:t+H-1} | z_t, a_{t-T+1:t-1})
(eq. cvae) with AdamW under linear warmup + cosine decay, beta optionally ramped up from 0.

Training is one run of `socialwm.training.Trainer` in <out>/ (a checkpoint every epoch, resumed
from when it matches the run's settings and world model; epoch e's contexts and noise seeded by
(seed, e)). When done: <out>/model.pt, <out>/history.json, and the held-out evaluation (`evaluate`).
"""
from __future__ import annotations

import logging
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.checkpoints import CheckpointError
from socialwm.cvae.config import CVAEConfig, TrainCVAEConfig
from socialwm.cvae.data import Contexts
from socialwm.cvae.model import CVAE
from socialwm.device import resolve_device
from socialwm.kinematics import integrate_chunk
from socialwm.training import Trainer, param_groups, seed_of, torch_threads
from socialwm.wm.data import cache_shape, open_split
from socialwm.wm.model import WorldModel, load_world_model

log = logging.getLogger(__name__)
AXES = ("fwd_m", "lat_m", "yaw_rad")
N_EXAMPLES = 6   # val contexts kept for the report's sample figure


def load_frozen_world_model(wm_path, device, action_bounds=None) -> WorldModel:
    """The world model in eval mode with gradients off; checks its action bounds against `action_bounds`
    ((low, high) of sim.robot) when given."""
    try:
        wm = load_world_model(wm_path, map_location=device)
    except ValueError as err:
        raise CheckpointError(str(err)) from None
    if action_bounds is not None:
        want = np.asarray(action_bounds, np.float64)
        have = np.stack([wm.actions.low.cpu().numpy(), wm.actions.high.cpu().numpy()]).astype(np.float64)
        if want.shape != (2, 3) or not np.allclose(want, have, atol=1e-6):
            raise CheckpointError(f"{wm_path}: the world model was trained with action bounds {have.tolist()}, "
                                  f"sim.robot gives {want.tolist()}; rerun stage 03 (make train_wm)")
    for p in wm.parameters():
        p.requires_grad_(False)
    return wm.eval()


def frozen_latents(wm: WorldModel, batch: dict) -> torch.Tensor:
    """z_t (B, M, D) float32 of a batch of contexts, from the frozen world model."""
    with torch.no_grad():
        return wm.encode(batch["tokens"]).float()


# ------------------------------------------------------------------------------------------
# held-out evaluation
# ------------------------------------------------------------------------------------------
def _mean_pairwise(x: torch.Tensor) -> torch.Tensor:
    """x (B, K, F) -> (B,) mean L2 distance over the K(K-1)/2 pairs."""
    k = x.shape[1]
    d = torch.cdist(x, x)
    iu = torch.triu_indices(k, k, 1)
    return d[:, iu[0], iu[1]].mean(-1)


@torch.no_grad()
def evaluate(model: CVAE, wm: WorldModel, contexts: Contexts, rows: np.ndarray, k: int, batch_size: int,
             seed: int, device) -> tuple[dict, dict]:
    """Held-out numbers of the proposer on contexts[rows] -> (numbers, examples).

    Reconstruction: the posterior-mean decode of each recorded chunk, L1 per axis in physical units
    (beside a repeat-the-last-action baseline). Proposals: k chunks per context from the prior, in
    normalised action units: mean pairwise L2 between the k chunks (diversity), mean and best-of-k
    per-element L1 to the recorded chunk, the zero-noise mode's L1; integrated into robot-frame xy
    trajectories: minADE / minFDE over the k [m] and the mean pairwise distance of their end points [m].
    examples: the first N_EXAMPLES contexts' recorded / realized chunks and k samples (physical)."""
    model.eval()
    gen = torch.Generator(device=device).manual_seed(seed_of(seed, "cvae", "eval"))
    acc: dict[str, torch.Tensor] = {}
    n, kl_dims = 0, None
    examples = {}

    def add(name, value):
        acc[name] = acc.get(name, 0.0) + value.double().sum(0)

    for lo in range(0, len(rows), batch_size):
        batch = contexts.batch(rows[lo:lo + batch_size], device)
        z = wm.encode(batch["tokens"]).float()
        a_hist, chunk = batch["a_hist"], batch["chunk"]
        b = len(chunk)
        add("recon_abs", (model.reconstruct(z, a_hist, chunk) - chunk).abs().mean(1))            # (B, 3)
        last = torch.nan_to_num(a_hist[:, -1], nan=0.0) if a_hist.shape[1] else torch.zeros_like(chunk[:, 0])
        add("repeat_abs", (last[:, None] - chunk).abs().mean(1))
        c = model.condition(z, a_hist)
        mean, log_var = model.posterior(model.actions.normalize(chunk), c)
        add("kl_dims", 0.5 * (mean.square() + log_var.exp() - 1.0 - log_var))                   # (B, latent)
        samples = model.sample(z, a_hist, k, generator=gen)                                       # (B, k, H, 3)
        s_norm, target = model.actions.normalize(samples), model.actions.normalize(chunk)
        l1 = (s_norm - target[:, None]).abs().mean(dim=(2, 3))                                    # (B, k)
        add("sample_l1", l1.mean(1))
        add("best_l1", l1.min(1).values)
        add("pairwise_l2", _mean_pairwise(s_norm.flatten(2)))
        mode = model.sample(z, a_hist, 1, include_mean=True)[:, 0]
        add("mode_l1", (model.actions.normalize(mode) - target).abs().mean(dim=(1, 2)))
        xy_s = integrate_chunk(samples.cpu())[..., 1:, :2]                                      # (B, k, H, 2)
        xy_d = integrate_chunk(chunk.cpu())[..., 1:, :2]                                        # (B, H, 2)
        dist = (xy_s - xy_d[:, None]).norm(dim=-1)                                              # (B, k, H)
        add("min_ade", dist.mean(-1).min(1).values)
        add("min_fde", dist[..., -1].min(1).values)
        add("endpoint_spread", _mean_pairwise(xy_s[:, :, -1]))
        if not examples:
            m = min(N_EXAMPLES, b)
            examples = {"chunk": chunk[:m].cpu().numpy(), "realized": batch["realized"][:m].cpu().numpy(),
                        "blocked": batch["blocked"][:m].cpu().numpy(), "samples": samples[:m].cpu().numpy(),
                        "a_hist": a_hist[:m].cpu().numpy()}
        n += b
    mean_of = {key: (v / max(n, 1)).tolist() for key, v in acc.items()}
    kl_dims = mean_of.pop("kl_dims")
    numbers = {
        "n_contexts": n, "k": k,
        "recon_l1_physical": dict(zip(AXES, mean_of["recon_abs"])),
        "repeat_last_l1_physical": dict(zip(AXES, mean_of["repeat_abs"])),
        "kl": float(sum(kl_dims)), "active_latent_dims": int(sum(v > 0.01 for v in kl_dims)),
        "diversity_pairwise_l2": mean_of["pairwise_l2"],
        "sample_l1": mean_of["sample_l1"], "best_of_k_l1": mean_of["best_l1"], "mode_l1": mean_of["mode_l1"],
        "min_ade_m": mean_of["min_ade"], "min_fde_m": mean_of["min_fde"],
        "endpoint_spread_m": mean_of["endpoint_spread"],
    }
    return numbers, examples


# ------------------------------------------------------------------------------------------
# the stage's entry point
# ------------------------------------------------------------------------------------------
def fit_on_frozen_latents(kind: str, collect_dir, cache_dir, wm_path, out_dir, model_cfg, cfg, build, finish,
                          action_bounds=None, stop_after_epoch: int | None = None,
                          logger: logging.Logger | None = None) -> dict:
    """What training a proposer on the frozen world model's latents takes, whichever the proposer (the
    CVAE here, the Diffusion Policy in socialwm.diffusion.train): the frozen world model (its action
    bounds checked against `action_bounds`) and the contexts of both splits, with clear errors; the
    fingerprint that a resumed checkpoint must match; the trainer's run; history.json and model.pt.
    build(wm, train_c, val_c, device, fingerprint) -> (model, trainer, its loss);
    finish(result, model, wm, train_c, val_c, trainer, device) fills the held-out evaluation of a
    complete run. Runs at cfg.num_threads torch threads (0 = as set), restored on return."""
    out_dir, logger = Path(out_dir), logger or log
    device = resolve_device(cfg.device)
    with torch_threads(cfg.num_threads):
        wm = load_frozen_world_model(wm_path, device, action_bounds)
        T, H = wm.cfg.history_len, wm.cfg.horizon_len
        train_shards, val_shards = (open_split(collect_dir, cache_dir, "train"),
                                    open_split(collect_dir, cache_dir, "val"))
        m_c, c = cache_shape(train_shards)
        if (m_c, c) != (wm.cache_tokens, wm.token_dim):
            raise CheckpointError(f"{wm_path}: the world model reads {wm.cache_tokens} x {wm.token_dim} cached tokens, "
                                  f"the encode cache holds {m_c} x {c}; rerun stage 03 (make train_wm)")
        train_c, val_c = Contexts(train_shards, T, H), Contexts(val_shards, T, H)
        if len(train_c) == 0 or len(val_c) == 0:
            raise ValueError(f"no contexts with a complete H={H}-step chunk in the "
                             f"{'train' if len(train_c) == 0 else 'val'} "
                             f"episodes; lower world_model.horizon_len or collect longer episodes")
        logger.info("train_%s: %d train / %d val contexts, T=%d (history %d actions), H=%d, z %d x %d, device %s",
                    kind, len(train_c), len(val_c), T, T - 1, H, wm.cfg.tokens, wm.cfg.dim, device)
        fingerprint = {kind: asdict(model_cfg),
                       "train": {k: v for k, v in asdict(cfg).items()
                                 if k not in ("progress", "num_threads", "max_train_minutes", "eval_k", "device")},
                       "world_model_sha256": io.sha256_file(wm_path), "contexts": [len(train_c), len(val_c)]}
        torch.manual_seed(cfg.seed)
        model, trainer, loss = build(wm, train_c, val_c, device, fingerprint)
        history = trainer.run(loss, stop_after_epoch)
        complete = trainer.complete
        train_s = round(sum(h["seconds"] for h in history), 2)
        trainer.write_history()
        result = {"history": history, "complete": complete, "truncated": trainer.truncated,
                  "model_path": out_dir / "model.pt", "evaluation": None, "examples": {},
                  "n_train_contexts": len(train_c), "n_val_contexts": len(val_c),
                  "parameters": sum(p.numel() for p in model.parameters()), "train_s": train_s}
        if not complete:
            return result
        model.save(out_dir / "model.pt", epochs=trainer.epoch, truncated=trainer.truncated,
                   world_model=str(wm_path), world_model_sha256=fingerprint["world_model_sha256"])
        finish(result, model, wm, train_c, val_c, trainer, device)
        return result


def train_cvae(collect_dir, cache_dir, wm_path, out_dir, cvae_cfg: CVAEConfig, train_cfg: TrainCVAEConfig,
               action_bounds=None, stop_after_epoch: int | None = None) -> dict:
    """Train the CVAE proposer on the frozen world model at `wm_path`, then evaluate it on the val split.

    T (history) and H (chunk length) are the world model's history_len / horizon_len. action_bounds:
    optional ((fwd_min, -lat_max, -yaw_max), (fwd_max, lat_max, yaw_max)) that the world model's must
    match. Writes out_dir/{checkpoint.pt, history.json, model.pt}. Returns {"history", "complete",
    "truncated", "model_path", "evaluation" (see `evaluate`; None when incomplete), "examples",
    "n_train_contexts", "n_val_contexts", "parameters", "train_s"}.
    stop_after_epoch: stop after that many epochs (simulates an interruption)."""
    cfg = train_cfg

    def build(wm, train_c, val_c, device, fingerprint):
        T, H = wm.cfg.history_len, wm.cfg.horizon_len
        model = CVAE(cvae_cfg, wm.cfg.tokens, wm.cfg.dim, T, H, wm.actions.low.tolist(),
                     wm.actions.high.tolist()).to(device)
        trainer = Trainer("train_cvae", model, train_c, val_c, cfg, cfg.epochs, out_dir, device, fingerprint,
                          param_groups(model.named_parameters(), cfg.weight_decay), tag=("cvae",),
                          val_tag=("cvae", "val"), val_seed=("cvae", "val", "torch"))
        ramp = cfg.beta_warmup_frac * trainer.total_steps

        def loss(batch, generator, step):
            z = frozen_latents(wm, batch)
            if step is None:  # held out: one posterior draw, at the full beta
                return model(z, batch["a_hist"], batch["chunk"], cfg.beta)
            beta = cfg.beta * (min(1.0, (step + 1) / ramp) if ramp >= 1 else 1.0)
            return {**model(z, batch["a_hist"], batch["chunk"], beta), "beta": beta}

        return model, trainer, loss

    def finish(result, model, wm, train_c, val_c, trainer, device):
        result["evaluation"], result["examples"] = evaluate(model, wm, val_c, trainer.val_rows, cfg.eval_k,
                                                            cfg.batch_size, cfg.seed, device)

    return fit_on_frozen_latents("cvae", collect_dir, cache_dir, wm_path, out_dir, cvae_cfg, cfg, build, finish,
                                 action_bounds, stop_after_epoch)
