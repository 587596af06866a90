"""The latent-representation ablation (paper table "latent representation ablation"), run by stage 08.

`run_latent_ablation(collect_dir, cache_dir, out_dir, cfg, encoder_cfg)` trains the end-to-end
LeWM encoders (one per readout: LeWM-CLS, LeWM-Patch), draws the probe's frame pairs and goals
once, and scores every representation on them:
  LeWM-CLS, LeWM-Patch                 trained here from pixels (socialwm.latent.lewm)
  <Encoder>-Global / -CLS, -Patch      the frozen encoder of the encode cache, 'global' / 'patch'
                                       variants (EfficientNet-Lite0 on the default profile;
                                       DINOv2-CLS / DINOv2-Patch when the cache holds DINOv2)
  DINOv2-CLS, DINOv2-Patch             encoded on the fly when the cache holds another encoder and
                                       the DINOv2 checkpoint file named by encoder_cfg exists
Returns {row name as the paper writes it: metrics (see probe.evaluate_representation)}.
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from socialwm import io
from socialwm.latent.config import LatentAblationConfig
from socialwm.latent.frames import FrameTable, PixelWindows, load_frame_table
from socialwm.latent.lewm import train_lewm
from socialwm.latent.probe import evaluate_representation, make_probe_set
from socialwm.wm.model import DEFAULT_ACTION_HIGH, DEFAULT_ACTION_LOW

log = logging.getLogger(__name__)
ENCODER_ROW_NAMES = {"efficientnet_lite0": ("EfficientNet-Lite0", "Global"), "dinov2_vits14": ("DINOv2", "CLS")}
LEWM_ROW_NAMES = {"cls": "LeWM-CLS", "patch": "LeWM-Patch"}
ROW_ORDER = ("LeWM-CLS", "LeWM-Patch", "DINOv2-CLS", "DINOv2-Patch")


def _cache_ids(table: FrameTable, cache) -> np.ndarray:
    """(F,) cache frame index of every global frame id (shards matched by the manifest's `source`)."""
    by_source = {s["source"]: k for k, s in enumerate(cache.manifest["shards"])}
    out = np.empty(len(table), np.int64)
    for s, file in enumerate(table.files):
        k = by_source.get(file)
        n = int(table.shard_start[s + 1] - table.shard_start[s])
        if k is None or int(cache.manifest["shards"][k]["frames"]) != n:
            raise FileNotFoundError(f"{cache.out_dir}: no cached features matching collect shard '{file}'; "
                                    f"rerun stage 02 (make encode_cache)")
        out[table.shard_start[s]:table.shard_start[s + 1]] = cache.frame_index(k, np.arange(n))
    return out


def _encode_frozen(encoder, table: FrameTable, ids: np.ndarray, batch: int, progress: bool):
    """Frozen encoder on the frames `ids` (decoded batch by batch) -> (tokens (n, M, C), global (n, C)) float16."""
    from tqdm import tqdm

    tokens, glob = [], []
    for lo in tqdm(range(0, len(ids), batch), desc=f"encode {encoder.name}", leave=False, disable=not progress):
        with torch.inference_mode():
            t, g = encoder.features(encoder.preprocess(table.decode(ids[lo:lo + batch])))
        tokens.append(t.float().cpu().numpy().astype(np.float16))
        glob.append(g.float().cpu().numpy().astype(np.float16))
    return np.concatenate(tokens), np.concatenate(glob)


def _lookup(ids_sorted: np.ndarray, values: np.ndarray):
    """features_fn over precomputed values of the sorted frame ids `ids_sorted`."""
    return lambda ids: values[np.searchsorted(ids_sorted, ids)].astype(np.float32)


def run_latent_ablation(collect_dir, cache_dir, out_dir, cfg: LatentAblationConfig, encoder_cfg=None,
                        action_low=DEFAULT_ACTION_LOW, action_high=DEFAULT_ACTION_HIGH,
                        stop_after_epoch: int | None = None) -> dict[str, dict]:
    """Train the LeWM variants (resumable) and score every representation on one probe set.

    collect_dir: stage 01's artifacts; cache_dir: stage 02's (None = no frozen-encoder rows);
    out_dir receives lewm_<variant>/{checkpoint.pt, model.pt, history.json} and meta.json (probe
    set sizes, wall seconds, skipped rows and why); encoder_cfg: the `encoder` params section (for
    the on-the-fly DINOv2 rows and their checkpoint path); action_low / action_high: the robot's
    command bounds (fwd, lat [m], yaw [rad]) for the LeWM predictor's action normaliser.
    Returns {row: metrics} in the paper's row order (LeWM, DINOv2, then the cache's encoder)."""
    from socialwm.device import resolve_device
    from socialwm.encoders.dinov2 import MissingCheckpointError
    from socialwm.encoders.registry import make_encoder

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    threads_before = torch.get_num_threads()
    if cfg.num_threads > 0:
        torch.set_num_threads(cfg.num_threads)
    try:
        device = resolve_device(cfg.device)
        t0 = time.perf_counter()
        table = load_frame_table(collect_dir)
        probe_set = make_probe_set(table, cfg)
        ids = probe_set.frame_ids()
        meta = {"probe_set": probe_set.describe(), "seconds": {}, "skipped": {}, "lewm": {}}
        log.info("latent: %d train / %d val pairs, %d goals x %.1f candidates, %d frames",
                 len(probe_set.train_pairs), len(probe_set.val_pairs), len(probe_set.goal_ids),
                 meta["probe_set"]["candidates_per_goal"], len(ids))
        rows: dict[str, dict] = {}

        def score(name: str, features_fn, extra_seconds: float = 0.0):
            t = time.perf_counter()
            rows[name] = evaluate_representation(name, features_fn, probe_set, cfg)
            meta["seconds"][name] = round(time.perf_counter() - t + extra_seconds, 1)

        # ---- LeWM, trained from pixels ----
        if cfg.lewm_variants:
            t = time.perf_counter()
            rng = np.random.default_rng([cfg.seed, 7])
            train_eps = table.episodes("train")
            if cfg.max_train_episodes and len(train_eps) > cfg.max_train_episodes:
                train_eps = np.sort(rng.choice(train_eps, cfg.max_train_episodes, replace=False))
            window = cfg.history_len + 1
            train_w = PixelWindows(table, train_eps, cfg.image_size, window, cfg.action)
            val_w = PixelWindows(table, table.episodes("val"), cfg.image_size, window, cfg.action)
            probe_px = table.decode(ids, cfg.image_size)
            meta["seconds"]["lewm_decode"] = round(time.perf_counter() - t, 1)
            log.info("latent: LeWM data: %d train episodes (%d windows), %d val windows, frames %dx%d (%.0fs)",
                     len(train_eps), len(train_w), len(val_w), cfg.image_size, cfg.image_size,
                     meta["seconds"]["lewm_decode"])
            for variant in cfg.lewm_variants:
                t = time.perf_counter()
                res = train_lewm(variant, train_w, val_w, cfg, out_dir / f"lewm_{variant}", device,
                                 action_low, action_high, stop_after_epoch=stop_after_epoch)
                train_s = time.perf_counter() - t
                meta["lewm"][variant] = {"epochs_run": len(res["history"]), "truncated": res["truncated"],
                                         "complete": res["complete"], "train_seconds": round(train_s, 1),
                                         "train_windows": len(train_w),
                                         "final_val": res["history"][-1]["val"] if res["history"] else None}
                if not res["complete"]:
                    meta["skipped"][LEWM_ROW_NAMES[variant]] = "training interrupted; rerun to resume"
                    continue
                model = res["model"]
                feats = model.features(probe_px, cfg.encode_batch_size * 4)
                score(LEWM_ROW_NAMES[variant], _lookup(ids, feats), train_s)
            del train_w, val_w, probe_px

        # ---- the frozen encoder of the encode cache ----
        cache_encoder = None
        if cache_dir is not None:
            from socialwm.encode_cache import load_cache

            cache = load_cache(cache_dir)
            cache_encoder = cache.manifest["encoder"]
            cids = _cache_ids(table, cache)[ids]
            base, glob_name = ENCODER_ROW_NAMES.get(cache_encoder, (cache_encoder, "Global"))
            score(f"{base}-{glob_name}", lambda q: cache.get(cids[np.searchsorted(ids, q)], "global"))
            score(f"{base}-Patch", lambda q: cache.get(cids[np.searchsorted(ids, q)], "patch"))

        # ---- DINOv2 on the fly, when its checkpoint is here ----
        if cache_encoder != "dinov2_vits14":
            if encoder_cfg is None:
                meta["skipped"]["DINOv2"] = "no encoder config given"
            elif not Path(encoder_cfg.dinov2_checkpoint).is_file():
                meta["skipped"]["DINOv2"] = f"checkpoint '{encoder_cfg.dinov2_checkpoint}' not found"
            else:
                try:
                    t = time.perf_counter()
                    enc_cfg = replace(encoder_cfg, name="dinov2_vits14", image_size=cfg.dinov2_image_size)
                    encoder = make_encoder(enc_cfg, device=device)
                    tokens, glob = _encode_frozen(encoder, table, ids, cfg.encode_batch_size, cfg.progress)
                    enc_s = time.perf_counter() - t
                    score("DINOv2-CLS", _lookup(ids, glob), enc_s / 2)
                    score("DINOv2-Patch", _lookup(ids, tokens), enc_s / 2)
                except MissingCheckpointError as err:
                    meta["skipped"]["DINOv2"] = str(err)
        for name, why in meta["skipped"].items():
            log.warning("latent: row(s) %s skipped: %s", name, why)
        meta["seconds"]["total"] = round(time.perf_counter() - t0, 1)
        io.write_json(out_dir / "meta.json", meta)
        order = [r for r in ROW_ORDER if r in rows] + [r for r in rows if r not in ROW_ORDER]
        return {r: rows[r] for r in order}
    finally:
        torch.set_num_threads(threads_before)

