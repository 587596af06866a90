"""Stage 03 training: the shared trunk, then each variant with its realizable-ID head.

Phases (paper section 4.2: "the ID head is randomly initialised on a pretrained trunk and
trained at ten times the trunk's learning rate"):
  pretrain   L_tf + L_ol + L_sig on the projector + predictor (shared by every variant)
  <variant>  from the pretrained trunk, with a fresh ID head (lr x id_lr_mult):
             social_wm: eq. 6, L_id's gradient reaches the trunk;
             latent_wm: eq. 3 only; its ID head is a stop-gradient probe, so the trunk never
             learns from realized actions (the ablation row "Latent WM").
Each phase is one run of `socialwm.training.Trainer` in <out>/<phase>/ (checkpoint every epoch,
resumed from; windows and SIGReg directions of epoch e seeded by (seed, phase, e)). Runs under
`torchrun` with DDP (windows split across ranks, SIGReg's batch statistics all-reduced); one
process is the default.
"""
from __future__ import annotations

import logging
import os
import zlib
from contextlib import nullcontext
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import torch
import torch.distributed as dist
from torch import nn

from socialwm.device import resolve_device
from socialwm.training import Trainer, param_groups, torch_threads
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
        if cfg.lambda_act > 0:
            out["act"], out["act_acc"] = self.action_contrast(z, a, pred, tf_copy, generator)
            loss = loss + cfg.lambda_act * out["act"]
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
                if self.id_mode == "probe" or cfg.id_imagined_detach:
                    src, dst = src.detach(), dst.detach()
                mean_i, log_var_i = m.inverse_normalized(src, dst)
                target_i = torch.cat([target[:, :T], target[:, T - 1:T - 1 + H]], dim=1)
                out["id_imagined"] = gaussian_nll(target_i, mean_i.float(), log_var_i.float()).mean()
                loss = loss + cfg.lambda_id_imagined * out["id_imagined"]
        out["loss"] = loss
        return out

    def action_contrast(self, z, a, pred, copy_err, generator=None):
        """InfoNCE of the teacher-forced predictions (B, T, M, D) with the windows' own actions against those
        with the actions of other windows of the batch (a random shift per negative) and with noisy copies of
        their own: per window and position, the logits are minus the squared errors to the next latent over
        temperature x the batch's copy-last error. Returns (loss, share of windows x positions where the own
        actions' error is the lowest)."""
        m, cfg = self.model, self.cfg
        T, b = m.cfg.history_len, z.shape[0]
        own = a[:, :T]
        shifts = (torch.randperm(b - 1, generator=generator)[:cfg.act_negatives] + 1).tolist() if b > 1 else []
        negatives = [torch.roll(own, shift, dims=0) for shift in shifts]
        for _ in range(cfg.act_perturbed):                                            # near misses of the own actions
            noise = torch.randn(own.shape, generator=generator).to(own) * cfg.act_perturb_std
            negatives.append((own + noise).clamp(-1.0, 1.0))
        if not negatives:                                                             # one window, no perturbed copies
            return pred.new_zeros(()).float(), pred.new_zeros(()).float()
        preds = [pred] + [m.predictor(z[:, :T], other) for other in negatives]
        err = torch.stack([(p - z[:, 1:T + 1]).float().square().mean(dim=(2, 3)) for p in preds], dim=-1)  # (B, T, 1+N)
        logits = -err / (cfg.act_temperature * copy_err.clamp_min(1e-8))
        loss = -torch.log_softmax(logits, dim=-1)[..., 0].mean()
        return loss, (err[..., 0] < err[..., 1:].amin(dim=-1)).float().mean().detach()


# ------------------------------------------------------------------------------------------
# runtime: DDP
# ------------------------------------------------------------------------------------------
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


# ------------------------------------------------------------------------------------------
# one phase
# ------------------------------------------------------------------------------------------
def phase_trainer(name: str, model: WorldModel, train: Windows, val: Windows, cfg: TrainWMConfig, epochs: int,
                  phase_dir: Path, device, rank: int, world: int, fingerprint: dict) -> tuple[Trainer, Callable]:
    """The trainer of one phase and its loss: L_WM under the phase's ID mode, the ID head at lr x id_lr_mult."""
    id_mode = ID_MODE[name]
    for p in model.inverse_dynamics.parameters():
        p.requires_grad_(id_mode != "none")
    objective = Objective(model, cfg, id_mode).to(device)
    ddp = (nn.parallel.DistributedDataParallel(objective, device_ids=[device.index] if device.type == "cuda" else None)
           if world > 1 else objective)
    autocast = (lambda: torch.autocast("cuda", dtype=torch.bfloat16)) if device.type == "cuda" else nullcontext
    id_head = [(n, p) for n, p in model.named_parameters() if n.startswith("inverse_dynamics.")]
    trunk = [(n, p) for n, p in model.named_parameters() if not n.startswith("inverse_dynamics.")]
    groups = param_groups(trunk, cfg.weight_decay, no_decay=("pos",))
    if id_mode != "none":
        groups += param_groups(id_head, cfg.weight_decay, cfg.id_lr_mult, no_decay=("pos",))

    def loss(batch, generator, step):
        step_fn = ddp if step is not None else objective  # DDP's forward is the training step
        with autocast():
            return step_fn(batch["tokens"], batch["nominal"], batch["realized"], generator)

    trainer = Trainer(name, model, train, val, cfg, epochs, phase_dir, device,
                      {**fingerprint, "phase": name, "epochs": epochs}, groups, tag=(name,), val_tag=("val",),
                      val_seed=("val", "sigreg"), rank=rank, world=world, logger=log)
    return trainer, loss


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
    with torch_threads(cfg.num_threads):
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
        fingerprint = {"world_model": asdict(wm_cfg),
                       "train": {k: v for k, v in asdict(cfg).items()
                                 if k not in ("progress", "max_train_minutes", "num_threads", "variants")},
                       "token_shape": [m_c, c], "windows": [len(train_w), len(val_w)], "world": world,
                       "action_bounds": [list(action_low), list(action_high)]}

        def fresh_model() -> WorldModel:
            torch.manual_seed(cfg.seed)
            return WorldModel(wm_cfg, c, m_c, action_low, action_high).to(device)

        results = {}
        phases = (["pretrain"] if cfg.pretrain_epochs > 0 else []) + list(cfg.variants)
        trunk_state = None
        for name in phases:
            model = fresh_model()
            if trunk_state is not None:  # the pretrained trunk; the ID head stays at its random init
                model.load_state_dict({k: v for k, v in trunk_state.items() if not k.startswith("inverse_dynamics.")},
                                      strict=False)
            epochs = cfg.pretrain_epochs if name == "pretrain" else cfg.joint_epochs
            trainer, loss = phase_trainer(name, model, train_w, val_w, cfg, epochs, out_dir / name, device, rank, world,
                                          {**fingerprint, "trunk": _state_digest(trunk_state)})
            history = trainer.run(loss, stop_after_epoch)
            trainer.write_history(phase=name)
            model_path = out_dir / name / "model.pt"
            if rank == 0 and trainer.complete:
                model.save(model_path, variant=name, epochs=trainer.epoch)
            results[name] = {"history": history, "model_path": model_path, "complete": trainer.complete,
                             "truncated": trainer.truncated}
            if not trainer.complete:
                break
            if name == "pretrain":
                trunk_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        return results


def _state_digest(state) -> str | None:
    """A short fingerprint of the trunk a variant starts from (so a retrained trunk restarts variants)."""
    if state is None:
        return None
    h = zlib.crc32(b"")
    for k in sorted(state):
        h = zlib.crc32(state[k].detach().cpu().float().numpy().tobytes(), h)
    return f"{h:08x}"
