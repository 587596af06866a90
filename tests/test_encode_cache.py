"""Stage 02: the cache holds exactly the encoder's features of every collected frame, in collect
order, resumes instead of recomputing, rebuilds when its inputs change, and names broken files."""
import hashlib
import json
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from socialwm.encode_cache import EncodeCacheError, build_cache, decode_jpeg_rgb, load_cache
from socialwm.encoders.config import EncodeCacheConfig, EncoderConfig
from socialwm.encoders.registry import make_encoder

ENC = EncoderConfig(name="efficientnet_lite0", tokens=4, image_size=64, device="cpu")
CACHE = EncodeCacheConfig(batch_size=3, num_threads=1, decode_workers=2)
SHARD_EPISODES = [[3, 2], [4]]  # frames per episode, per shard


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One intra-op thread: on a shared 2-core box OpenMP barriers with 2 threads can be 10-30x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def write_shard(path, rng, episode_frames):
    n = sum(episode_frames)
    blobs = [cv2.imencode(".jpg", rng.integers(0, 256, (48, 64, 3), dtype=np.uint8))[1].ravel() for _ in range(n)]
    offsets = np.concatenate([[0], np.cumsum([len(b) for b in blobs])]).astype(np.int64)
    np.savez(path, frames_jpeg=np.concatenate(blobs).astype(np.uint8), frame_offsets=offsets,
             ep_frame_start=np.concatenate([[0], np.cumsum(episode_frames)]).astype(np.int64),
             actions=np.zeros((n, 3), np.float32))
    return {"file": f"shards/{path.name}", "episodes": len(episode_frames), "frames": n,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


@pytest.fixture
def collect_dir(tmp_path):
    d = tmp_path / "collect"
    (d / "shards").mkdir(parents=True)
    rng = np.random.default_rng(0)
    index = [write_shard(d / "shards" / f"shard_{k:05d}.npz", rng, eps) for k, eps in enumerate(SHARD_EPISODES)]
    (d / "shards.json").write_text(json.dumps({"shards": index}))
    return d


def decoded_frames(collect_dir, k):
    with np.load(collect_dir / "shards" / f"shard_{k:05d}.npz") as z:
        jpeg, offsets = z["frames_jpeg"], z["frame_offsets"]
    return np.stack([decode_jpeg_rgb(jpeg, offsets, i) for i in range(len(offsets) - 1)])


def test_cache_holds_the_encoder_features_of_every_frame(collect_dir, tmp_path):
    out = tmp_path / "encode_cache"
    result = build_cache(collect_dir, out, ENC, CACHE, progress=False)
    manifest = json.loads((out / "manifest.json").read_text())
    for key in ("encoder", "weights", "frames", "tokens", "dim", "dtype", "image_size",
                "shards", "images_per_s", "cache_bytes", "variant", "variants"):
        assert key in manifest, key
    assert manifest["encoder"] == "efficientnet_lite0" and manifest["frames"] == 9
    assert (manifest["tokens"], manifest["dim"], manifest["dtype"], manifest["image_size"]) == (4, 320, "float16", 64)
    assert manifest["weights"]["file"] == "efficientnet-lite0-57934424.pth" and len(manifest["weights"]["sha256"]) == 64
    assert result["images_per_s"] > 0 and result["cache_bytes"] > 0 and result["encoded_frames"] == 9

    cache = load_cache(out)
    encoder = make_encoder(ENC)
    for k in range(2):
        frames = decoded_frames(collect_dir, k)
        with torch.inference_mode():
            tokens, glob = encoder.features(encoder.preprocess(frames))
        assert cache.tokens[k].shape == (len(frames), 4, 320) and cache.tokens[k].dtype == np.float16
        np.testing.assert_allclose(cache.tokens[k].astype(np.float32), tokens.numpy(), rtol=2e-3, atol=2e-3)
        np.testing.assert_allclose(cache.global_[k].astype(np.float32), glob.numpy(), rtol=2e-3, atol=2e-3)

    # global frame index <-> (shard, frame), and episode ranges from the collect shards
    assert len(cache) == 9
    shard, local = cache.locate([0, 4, 5, 8])
    assert shard.tolist() == [0, 0, 1, 1] and local.tolist() == [0, 4, 0, 3]
    assert cache.frame_index(1, 2) == 7
    np.testing.assert_array_equal(cache.get([5, 8]), cache.tokens[1][[0, 3]])
    assert cache.get([5], variant="global").shape == (1, 320)
    assert cache.episode_frames(0, 1) == (3, 5)


def test_second_run_resumes_and_stale_shards_are_rebuilt(collect_dir, tmp_path):
    out = tmp_path / "encode_cache"
    build_cache(collect_dir, out, ENC, CACHE, progress=False)
    mtimes = {p.name: p.stat().st_mtime_ns for p in (out / "tokens").glob("*.npy")}

    again = build_cache(collect_dir, out, ENC, CACHE, progress=False)
    assert again["skipped_shards"] == 2 and again["encoded_frames"] == 0
    assert {p.name: p.stat().st_mtime_ns for p in (out / "tokens").glob("*.npy")} == mtimes

    # the collect output of shard 1 changed: only that shard is re-encoded
    index = json.loads((collect_dir / "shards.json").read_text())
    index["shards"][1]["sha256"] = "0" * 64
    (collect_dir / "shards.json").write_text(json.dumps(index))
    changed = build_cache(collect_dir, out, ENC, CACHE, progress=False)
    assert changed["skipped_shards"] == 1 and changed["encoded_frames"] == 4

    # the encoder config changed: everything is rebuilt with the new shape
    rebuilt = build_cache(collect_dir, out, replace(ENC, tokens=16), CACHE, progress=False)
    assert rebuilt["skipped_shards"] == 0 and rebuilt["encoded_frames"] == 9
    assert load_cache(out).tokens[0].shape == (5, 16, 320)


def test_missing_or_corrupt_shards_are_named(collect_dir, tmp_path):
    out = tmp_path / "encode_cache"
    build_cache(collect_dir, out, ENC, CACHE, progress=False)
    victim = out / "tokens" / "shard_00001.npy"
    victim.unlink()
    with pytest.raises(EncodeCacheError, match="shard_00001.npy.*missing"):
        load_cache(out)

    repaired = build_cache(collect_dir, out, ENC, CACHE, progress=False)  # resume repairs exactly that shard
    assert repaired["encoded_frames"] == 4 and load_cache(out).tokens[1].shape == (4, 4, 320)
    glob_file = out / "global" / "shard_00000.npy"
    glob_file.write_bytes(glob_file.read_bytes()[:200])  # truncated
    with pytest.raises(EncodeCacheError, match="shard_00000.npy.*corrupt"):
        load_cache(out)

    (collect_dir / "shards" / "shard_00000.npz").write_bytes(b"not a zip")
    with pytest.raises(EncodeCacheError, match="shard_00000.npz"):
        build_cache(collect_dir, out, ENC, CACHE, progress=False)
    assert not (out / "manifest.json").exists()  # nothing stale left for a later stage to read


def test_openvino_cache_equals_the_torch_cache_and_the_manifest_says_which(collect_dir, tmp_path):
    out = tmp_path / "encode_cache"
    torch_cache = build_cache(collect_dir, out, ENC, CACHE, progress=False)
    torch_tokens = [np.array(t) for t in load_cache(out).tokens]
    assert torch_cache["runtime"] == "torch"
    ov = build_cache(collect_dir, out, replace(ENC, runtime="openvino"), CACHE, progress=False)
    assert ov["encoded_frames"] == 9  # another runtime, another key: every shard is rebuilt
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["runtime"] == "openvino" and manifest["encoder_config"]["runtime"] == "openvino"
    for k, tokens in enumerate(load_cache(out).tokens):  # equal up to the fp16 storage rounding
        np.testing.assert_allclose(tokens.astype(np.float32), torch_tokens[k].astype(np.float32), rtol=2e-3, atol=2e-3)
