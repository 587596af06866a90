"""Stage 02 logic: encode every collected frame once with the frozen encoder, cache fp16 features.

Reads   collect_dir/shards.json and collect_dir/shards/shard_XXXXX.npz
        (frames_jpeg uint8 (B,), frame_offsets int64 (F+1,), ep_frame_start int64 (E+1,)).
Writes  out_dir/tokens/shard_XXXXX.npy  (F, M, C) float16   pooled patch tokens ('patch' variant)
        out_dir/global/shard_XXXXX.npy  (F, C)    float16   CLS / global-pool ('global' variant)
        out_dir/tokens/shard_XXXXX.json                     what a shard was built from (resume key)
        out_dir/manifest.json                               docs/artifacts.md contract
Frame i of cache shard k is frame i of collect shard k. Every file is written under a temp name and
moved into place with os.replace, so an interrupted run leaves only complete shards and resumes.
"""
from __future__ import annotations

import json
import logging
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from socialwm import io
from socialwm.collect import decode_jpeg_rgb  # noqa: F401  (the shard format is collect's)
from socialwm.device import resolve_device
from socialwm.encoders.base import FrozenEncoder
from socialwm.encoders.config import EncodeCacheConfig, EncoderConfig
from socialwm.encoders.dinov2 import DinoV2ViTS14Encoder, MissingCheckpointError
from socialwm.encoders.registry import make_encoder
from socialwm.errors import ArtifactError

log = logging.getLogger(__name__)

CACHE_FORMAT = 1
VARIANTS = ("patch", "global")  # both are written: tokens/ holds 'patch', global/ holds 'global'
MANIFEST = "manifest.json"


EncodeCacheError = ArtifactError  # a missing, stale or corrupt encode-cache or collect artifact


def read_collect_index(collect_dir) -> list[dict]:
    """collect_dir/shards.json -> list of {file, episodes, frames, sha256}."""
    path = Path(collect_dir) / "shards.json"
    shards = io.read_json(path, "collect index", "collect", fields=("shards",))["shards"]
    try:
        for s in shards:
            s["file"], int(s["frames"]), s["sha256"]
    except (KeyError, TypeError, ValueError) as err:
        raise io.artifact_error(path, f"collect index in another format (a shard lacks {err})", "collect") from None
    return shards


def encoder_key(encoder: FrozenEncoder) -> dict:
    """Everything that changes the cached numbers: a shard built under another key is stale."""
    return {"format": CACHE_FORMAT, "encoder": encoder.name, "weights_sha256": encoder.weights_sha256,
            "tokens": encoder.tokens, "dim": encoder.dim, "image_size": encoder.image_size,
            "dtype": "float16", "runtime": encoder.runtime}


def _autocast(device: torch.device, cache_cfg: EncodeCacheConfig):
    """bf16/fp16 autocast on CUDA only; a no-op context elsewhere."""
    enabled = device.type == "cuda" and cache_cfg.cuda_autocast != "none"
    dtype = torch.float16 if cache_cfg.cuda_autocast == "float16" else torch.bfloat16
    return torch.autocast(device_type=device.type, dtype=dtype, enabled=enabled)


def _precision(device: torch.device, cache_cfg: EncodeCacheConfig) -> str:
    if device.type == "cuda" and cache_cfg.cuda_autocast != "none":
        return f"autocast_{cache_cfg.cuda_autocast}"
    return "float32"


# --------------------------------------------------------------------------------------------
# building
# --------------------------------------------------------------------------------------------
def _shard_paths(out_dir: Path, collect_file: str) -> tuple[Path, Path, Path]:
    stem = Path(collect_file).stem
    return (out_dir / "tokens" / f"{stem}.npy", out_dir / "global" / f"{stem}.npy",
            out_dir / "tokens" / f"{stem}.json")


def _open_checked(path: Path, shape: tuple, what: str) -> np.ndarray:
    """Memory-map a cache .npy read-only; EncodeCacheError naming the file if missing or wrong."""
    return io.load_npy(path, what, "encode_cache", shape=shape, dtype=np.float16)


def _shard_is_current(out_dir: Path, shard: dict, key: dict, dim: int, tokens: int) -> bool:
    tok_path, glob_path, meta_path = _shard_paths(out_dir, shard["file"])
    try:
        meta = json.loads(meta_path.read_text())
        if (meta.get("source_sha256") != shard["sha256"] or meta.get("key") != key
                or meta.get("frames") != int(shard["frames"])):
            return False
        n = int(shard["frames"])
        _open_checked(tok_path, (n, tokens, dim), "token shard")
        _open_checked(glob_path, (n, dim), "global shard")
        return True
    except (OSError, ValueError, EncodeCacheError):
        return False


def _encode_shard(encoder: FrozenEncoder, collect_dir: Path, shard: dict, out_dir: Path, key: dict,
                  cache_cfg: EncodeCacheConfig, pool: ThreadPoolExecutor, pbar) -> dict:
    """Stream one collect shard through the encoder into its token/global .npy pair."""
    src = collect_dir / shard["file"]
    tok_path, glob_path, meta_path = _shard_paths(out_dir, shard["file"])
    data = io.load_npz(src, "collect shard", "collect", keys=("frames_jpeg", "frame_offsets", "ep_frame_start"))
    jpeg = data["frames_jpeg"]
    offsets = data["frame_offsets"].astype(np.int64)
    ep_frame_start = data["ep_frame_start"].astype(np.int64)
    n = len(offsets) - 1
    if n != int(shard["frames"]):
        raise io.artifact_error(src, f"collect shard has {n} frames but shards.json says {shard['frames']}", "collect")
    tok_tmp = tok_path.with_name(tok_path.stem + ".tmp.npy")
    glob_tmp = glob_path.with_name(glob_path.stem + ".tmp.npy")
    tok_out = np.lib.format.open_memmap(tok_tmp, mode="w+", dtype=np.float16, shape=(n, encoder.tokens, encoder.dim))
    glob_out = np.lib.format.open_memmap(glob_tmp, mode="w+", dtype=np.float16, shape=(n, encoder.dim))

    bs = cache_cfg.batch_size
    submit = lambda lo: [pool.submit(decode_jpeg_rgb, jpeg, offsets, i, str(src)) for i in range(lo, min(lo + bs, n))]
    pending = submit(0) if n else []
    for lo in range(0, n, bs):
        frames = [f.result() for f in pending]
        pending = submit(lo + bs) if lo + bs < n else []  # decode the next batch while this one encodes
        with torch.inference_mode(), _autocast(encoder.device, cache_cfg):
            tokens, glob = encoder.features(encoder.preprocess(frames))
        tokens, glob = tokens.float(), glob.float()
        if not (torch.isfinite(tokens).all() and torch.isfinite(glob).all()):
            raise EncodeCacheError(f"non-finite features for frames {lo}..{lo + len(frames)} of '{src}'")
        tok_out[lo:lo + len(frames)] = tokens.cpu().numpy().astype(np.float16)
        glob_out[lo:lo + len(frames)] = glob.cpu().numpy().astype(np.float16)
        pbar.update(len(frames))
    tok_out.flush()
    glob_out.flush()
    del tok_out, glob_out
    os.replace(tok_tmp, tok_path)
    os.replace(glob_tmp, glob_path)
    meta = {"source": shard["file"], "source_sha256": shard["sha256"], "frames": n, "key": key,
            "ep_frame_start": ep_frame_start.tolist()}
    io.write_json(meta_path, meta)  # written last: its presence means the shard is complete
    return meta


def build_cache(collect_dir, out_dir, enc_cfg: EncoderConfig, cache_cfg: EncodeCacheConfig,
                progress: bool = True) -> dict:
    """Encode all collected frames into out_dir (resumable); returns the manifest dict
    (plus run statistics: encoded_frames, skipped_shards, seconds)."""
    collect_dir, out_dir = Path(collect_dir), Path(out_dir)
    shards = read_collect_index(collect_dir)
    (out_dir / "tokens").mkdir(parents=True, exist_ok=True)
    (out_dir / "global").mkdir(parents=True, exist_ok=True)
    threads_before = torch.get_num_threads()
    if cache_cfg.num_threads > 0:
        torch.set_num_threads(cache_cfg.num_threads)
    try:
        encoder = make_encoder(enc_cfg)
        key = encoder_key(encoder)
        todo = [s for s in shards if not _shard_is_current(out_dir, s, key, encoder.dim, encoder.tokens)]
        old_manifest = out_dir / MANIFEST
        previous = None
        if old_manifest.is_file() and not todo:
            try:
                previous = json.loads(old_manifest.read_text())
            except (OSError, ValueError):
                previous = None
        if todo and old_manifest.exists():
            old_manifest.unlink()  # never leave a manifest describing shards that are being rewritten
        _remove_orphans(out_dir, shards)

        n_todo = sum(int(s["frames"]) for s in todo)
        log.info("encode_cache: %d/%d shards to encode (%d frames) with %s on %s", len(todo), len(shards),
                 n_todo, encoder.name, encoder.device)
        t0 = time.perf_counter()
        with tqdm(total=n_todo, unit="img", desc=f"encode {encoder.name}", disable=not progress) as pbar, \
                ThreadPoolExecutor(max_workers=max(1, cache_cfg.decode_workers)) as pool:
            for s in todo:
                _encode_shard(encoder, collect_dir, s, out_dir, key, cache_cfg, pool, pbar)
        if encoder.device.type == "cuda":
            torch.cuda.synchronize()
        seconds = time.perf_counter() - t0
    finally:
        torch.set_num_threads(threads_before)

    entries, start = [], 0
    for s in shards:
        tok_path, glob_path, meta_path = _shard_paths(out_dir, s["file"])
        meta = io.read_json(meta_path, "cache shard record", "encode_cache", fields=("ep_frame_start",))
        entries.append({"file": str(tok_path.relative_to(out_dir)), "global_file": str(glob_path.relative_to(out_dir)),
                        "frames": int(s["frames"]), "frame_start": start, "source": s["file"],
                        "source_sha256": s["sha256"],
                        "episodes": int(s.get("episodes", len(meta["ep_frame_start"]) - 1)),
                        "ep_frame_start": meta["ep_frame_start"]})
        start += int(s["frames"])
    if n_todo:
        images_per_s = n_todo / max(seconds, 1e-9)
    else:
        images_per_s = previous.get("images_per_s") if previous else None
    cache_bytes = sum(p.stat().st_size for d in ("tokens", "global") for p in (out_dir / d).glob("*")
                      if not p.name.endswith(".tmp.npy"))
    desc = encoder.describe()
    manifest = {
        "encoder": desc["encoder"], "weights": desc["weights"], "frames": start, "tokens": encoder.tokens,
        "dim": encoder.dim, "dtype": "float16", "image_size": encoder.image_size,
        "variant": enc_cfg.variant, "variants": {"patch": "tokens", "global": "global"},
        "shards": entries, "images_per_s": images_per_s, "cache_bytes": cache_bytes,
        "device": str(encoder.device), "runtime": encoder.runtime,
        "precision": _precision(encoder.device, cache_cfg), "encoder_config": asdict(enc_cfg), "format": CACHE_FORMAT,
    }
    io.write_json(out_dir / MANIFEST, manifest)
    log.info("encode_cache: %d frames in cache (%d encoded, %d/%d shards skipped), %s img/s, %.1f MB on disk",
             start, n_todo, len(shards) - len(todo), len(shards),
             f"{images_per_s:.1f}" if images_per_s else "n/a", cache_bytes / 1e6)
    return {**manifest, "encoded_frames": n_todo, "skipped_shards": len(shards) - len(todo), "seconds": seconds}


def _remove_orphans(out_dir: Path, shards: list[dict]) -> None:
    """Delete cache shards (and leftover temp files) whose collect shard no longer exists."""
    keep = {Path(s["file"]).stem for s in shards}
    for d in ("tokens", "global"):
        for p in (out_dir / d).glob("*"):
            stem = p.name.split(".")[0]
            if stem not in keep or ".tmp" in p.name:
                p.unlink()


# --------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------
class EncodeCache:
    """Read-only view of a built cache: per-shard memmaps and frame indexing.

    tokens[k] (F_k, M, C) and global_[k] (F_k, C) float16 memmaps; a global frame index g
    (0 .. frames-1, shards concatenated in order) maps to (shard k, local frame i).
    """

    def __init__(self, out_dir, manifest: dict, tokens: list, global_: list):
        self.out_dir = Path(out_dir)
        self.manifest = manifest
        self.tokens = tokens
        self.global_ = global_
        self.shard_frame_start = np.array([0] + [s["frames"] for s in manifest["shards"]], dtype=np.int64).cumsum()
        self.frames = int(self.shard_frame_start[-1])
        self.dim = manifest["dim"]
        self.num_tokens = manifest["tokens"]

    def __len__(self) -> int:
        return self.frames

    def frame_index(self, shard: int, frame) -> np.ndarray | int:
        """(shard k, local frame i) -> global frame index."""
        return self.shard_frame_start[shard] + frame

    def locate(self, index) -> tuple[np.ndarray, np.ndarray]:
        """Global frame index (int or array) -> (shard k, local frame i)."""
        index = np.asarray(index, dtype=np.int64)
        if index.size and (index.min() < 0 or index.max() >= self.frames):
            raise IndexError(f"frame index out of range [0, {self.frames})")
        shard = np.searchsorted(self.shard_frame_start, index, side="right") - 1
        return shard, index - self.shard_frame_start[shard]

    def episode_frames(self, shard: int, episode: int) -> tuple[int, int]:
        """Local frame range [start, stop) of episode e of shard k (from the collect ep_frame_start)."""
        starts = self.manifest["shards"][shard]["ep_frame_start"]
        return starts[episode], starts[episode + 1]

    @property
    def variant(self) -> str:
        """The representation the encoder config asked downstream to use ('patch' or 'global')."""
        return self.manifest.get("variant", "patch")

    def get(self, index, variant: str | None = None) -> np.ndarray:
        """Global frame indices (any shape) -> float16 (..., M, C) for 'patch' or (..., C) for
        'global' (default: the manifest's variant)."""
        variant = variant or self.variant
        if variant not in VARIANTS:
            raise ValueError(f"variant={variant!r}: must be one of {list(VARIANTS)}")
        arrays = self.tokens if variant == "patch" else self.global_
        index = np.asarray(index, dtype=np.int64)
        shard, local = self.locate(index.ravel())
        out = np.empty((index.size,) + arrays[0].shape[1:], dtype=np.float16)
        for k in np.unique(shard):
            sel = shard == k
            out[sel] = arrays[k][local[sel]]
        return out.reshape(index.shape + arrays[0].shape[1:])


def load_cache(out_dir) -> EncodeCache:
    """Open a built cache; EncodeCacheError naming the missing / corrupt file otherwise."""
    out_dir = Path(out_dir)
    manifest = io.read_json(out_dir / MANIFEST, "encode-cache manifest", "encode_cache",
                            fields=("encoder", "weights", "frames", "tokens", "dim", "dtype", "image_size", "shards"))
    m, c = manifest["tokens"], manifest["dim"]
    tokens, global_ = [], []
    for s in manifest["shards"]:
        tokens.append(_open_checked(out_dir / s["file"], (s["frames"], m, c), "token shard"))
        global_.append(_open_checked(out_dir / s["global_file"], (s["frames"], c), "global shard"))
    return EncodeCache(out_dir, manifest, tokens, global_)


# --------------------------------------------------------------------------------------------
# benchmark
# --------------------------------------------------------------------------------------------
def bench_encoder(enc_cfg: EncoderConfig, image_size: int, batch: int = 64, repeats: int = 5,
                  latency_runs: int = 20, autocast: str = "bfloat16",
                  random_weights_if_missing: bool = False) -> dict:
    """Throughput at `batch` and median batch-1 latency of preprocess + encode on uint8 frames
    already at image_size x image_size (the rendered resolution). Returns images_per_s and
    latency_ms (median over latency_runs), with the device and thread count used.
    random_weights_if_missing: time DINOv2 with random weights when its checkpoint is absent
    (speed does not depend on the weights)."""
    cfg = replace(enc_cfg, image_size=image_size)
    try:
        encoder = make_encoder(cfg)
    except MissingCheckpointError:
        if not random_weights_if_missing:
            raise
        encoder = DinoV2ViTS14Encoder(cfg.tokens, cfg.image_size, checkpoint=None).to(resolve_device(cfg.device))
    cache_cfg = EncodeCacheConfig(cuda_autocast=autocast)
    frames = np.random.default_rng(0).integers(0, 256, (batch, image_size, image_size, 3), dtype=np.uint8)
    sync = torch.cuda.synchronize if encoder.device.type == "cuda" else (lambda: None)

    def run(x):
        with torch.inference_mode(), _autocast(encoder.device, cache_cfg):
            out = encoder.features(encoder.preprocess(x))
        sync()
        return out

    run(frames)  # warm-up
    batch_s = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run(frames)
        batch_s.append(time.perf_counter() - t0)
    run(frames[:1])
    lat = []
    for i in range(latency_runs):
        t0 = time.perf_counter()
        run(frames[i % batch:i % batch + 1])
        lat.append(time.perf_counter() - t0)
    return {"encoder": encoder.name, "image_size": image_size, "tokens": encoder.tokens, "dim": encoder.dim,
            "batch": batch, "images_per_s": batch / float(np.median(batch_s)),
            "latency_ms": 1000.0 * float(np.median(lat)), "device": str(encoder.device),
            "precision": _precision(encoder.device, cache_cfg), "threads": torch.get_num_threads(),
            "weights_sha256": encoder.weights_sha256}
