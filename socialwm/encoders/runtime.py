"""A frozen encoder's backbone compiled by OpenVINO's CPU plugin (encoder.runtime = openvino).

The backbone ``x (B,3,S,S) float32 -> (grid (B,C,h,w), global (B,C))`` is converted once from the
encoder's own loaded torch weights (torch.export, batch dynamic, S fixed), saved as OpenVINO IR
under the system temp dir keyed by encoder, weights sha256, S and OpenVINO version (never in the
repository), and compiled for fp32 inference with torch's current intra-op thread count. Preprocessing
and token pooling stay in torch. At load, one probe batch must match torch eager to
PROBE_RTOL * max|torch|, otherwise the saved IR is rebuilt (and a second mismatch raises).
"""
from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

os.environ.setdefault("OPENVINO_TELEMETRY_OPTOUT", "1")  # `import openvino` starts usage reporting unless told not to
PROBE_RTOL = 1e-4
OPENVINO_CPU_CONFIG = {"PERFORMANCE_HINT": "LATENCY",
                       "INFERENCE_PRECISION_HINT": "f32",  # the default is bf16 on AMX / AVX512-bf16 CPUs
                       "ENABLE_CPU_PINNING": False}        # eval worker processes share the cores


class _Backbone(nn.Module):
    def __init__(self, encoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, x):
        return self.encoder.backbone(x)


def ir_cache_dir(encoder) -> Path | None:
    """Where the IR of this encoder's weights at its image size lives (None: random weights, not saved)."""
    import openvino as ov

    if encoder.weights_sha256 is None:
        return None
    version = re.sub(r"[^0-9A-Za-z.]+", "_", ov.__version__)
    key = f"{encoder.name}_{encoder.weights_sha256[:16]}_{encoder.image_size}px_ov{version}"
    return Path(tempfile.gettempdir()) / "socialwm_openvino" / key


def convert(encoder):
    """The encoder's torch backbone -> an OpenVINO model (via torch.export), batch dynamic, S x S fixed."""
    import openvino as ov

    s = encoder.image_size
    with torch.no_grad():
        program = torch.export.export(_Backbone(encoder).eval(), (torch.zeros(2, 3, s, s),),
                                      dynamic_shapes=({0: torch.export.Dim("batch", min=1, max=2 ** 16)},))
        model = ov.convert_model(program)
    model.reshape({model.inputs[0]: ov.PartialShape([-1, 3, s, s])})
    return model


def cached_ir(path: Path | None, convert_fn, core, rebuild: bool = False):
    """The OpenVINO model saved at `path` (a directory), or convert_fn()'s, saved there atomically (a directory
    renamed into place: concurrent processes never read a half-written IR); path None: converted, not saved."""
    import openvino as ov

    if path is None:
        return convert_fn()
    if rebuild:
        shutil.rmtree(path, ignore_errors=True)
    if (path / "model.xml").is_file():
        return core.read_model(path / "model.xml")
    model = convert_fn()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=path.name + ".tmp"))
    ov.save_model(model, tmp / "model.xml", compress_to_fp16=False)
    try:
        os.rename(tmp, path)
    except OSError:  # another process saved it first
        shutil.rmtree(tmp, ignore_errors=True)
    return model


def load_or_convert(encoder, core, rebuild: bool = False):
    """Read the encoder's saved IR, or convert and save it."""
    return cached_ir(ir_cache_dir(encoder), lambda: convert(encoder), core, rebuild)


def compile_cpu(core, model, threads: int):
    """An infer request of `model` on the CPU plugin, fp32, with `threads` intra-op threads."""
    return core.compile_model(model, "CPU", {**OPENVINO_CPU_CONFIG, "INFERENCE_NUM_THREADS": threads}
                              ).create_infer_request()


class OpenVINOBackbone:
    """Callable x (B,3,S,S) float32 CPU tensor -> (grid, global) float32 tensors, like encoder.backbone.

    Compiled per intra-op thread count (follows ``torch.get_num_threads()`` at call time)."""

    def __init__(self, encoder):
        import openvino as ov

        self.core = ov.Core()
        self.requests: dict[int, object] = {}
        probe = encoder.preprocess(np.random.default_rng(0).integers(0, 256, (2, 32, 32, 3), dtype=np.uint8))
        with torch.inference_mode():
            want = encoder.backbone(probe)
        for attempt in range(2):
            self.model = load_or_convert(encoder, self.core, rebuild=attempt > 0)
            self.requests.clear()
            got = self(probe)
            err = max(float((g - w).abs().max() / w.abs().max().clamp_min(1e-12)) for g, w in zip(got, want))
            if err <= PROBE_RTOL:
                return
        raise RuntimeError(f"OpenVINO {encoder.name} differs from torch eager by {err:.2e} (relative) "
                           f"> {PROBE_RTOL}; use encoder.runtime: torch")

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        threads = torch.get_num_threads()
        if threads not in self.requests:
            self.requests[threads] = compile_cpu(self.core, self.model, threads)
        out = self.requests[threads].infer({0: x.detach().float().contiguous().numpy()})
        return tuple(torch.from_numpy(np.array(out[i])) for i in range(len(out)))  # copies: buffers are reused
