"""Stage 02: encode every collected frame once with the frozen pretrained encoder.

Reads:  params.yaml sections `encoder`, `encode_cache`; artifacts/<profile>/collect/shards.json + shards.
Writes: artifacts/<profile>/encode_cache/{tokens,global}/shard_XXXXX.npy (fp16, memory-mapped),
        manifest.json; reports/<profile>/encode_cache.md.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import io, pipeline  # noqa: E402
from socialwm.encode_cache import build_cache  # noqa: E402
from socialwm.report.figures import md_table  # noqa: E402

with pipeline.stage("encode_cache") as run:
    enc_cfg, cache_cfg = run.params["encoder"], run.params["encode_cache"]
    manifest = build_cache(run.artifact("collect"), run.out_dir, enc_cfg, cache_cfg)
    rows = [[k, manifest[k]] for k in ("encoder", "frames", "tokens", "dim", "dtype", "image_size")]
    rows += [["weights", f"`{manifest['weights']['file']}` sha256 `{manifest['weights']['sha256'][:16]}...`"],
             ["images / s", round(float(manifest.get("images_per_s", 0.0)), 1)],
             ["cache size [MB]", round(manifest.get("cache_bytes", 0) / 1e6, 1)]]
    io.write_text(run.report_dir / "encode_cache.md", "\n".join([
        f"# Encode cache (profile `{run.profile}`)", "",
        "Frozen encoder features of every collected frame. The paper encodes 224x224 frames with "
        "DINOv2-small into M=16 tokens of D=384; see the README for how our default differs.", "",
        md_table(["", "value"], rows), ""]))
    run.summary(frames=manifest["frames"], images_per_s=round(float(manifest.get("images_per_s", 0.0)), 1),
                cache_mb=round(manifest.get("cache_bytes", 0) / 1e6, 1))
