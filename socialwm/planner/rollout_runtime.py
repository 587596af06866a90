"""The planner's world-model rollout compiled by OpenVINO's CPU plugin (planner.rollout_runtime = openvino).

`OpenVINORollout(wm)(z_ctx, a_ctx, a_future)` is `socialwm.planner.imagine.shared_rollout(wm, ...)`: one
model per context length Tc (1..history_len) and horizon H (the rollout's loop is unrolled for them), the
batch of histories B and the candidate count K dynamic, converted from the world model's own loaded weights
(torch.export) and saved as OpenVINO IR under the system temp dir keyed by a hash of the weights and config,
Tc, H and the OpenVINO version (never in the repository), compiled for fp32 inference with torch's current
intra-op thread count (and for one history at its exact shape). At a model's first use, one probe rollout
must match torch eager to PROBE_RTOL * max|torch|, otherwise the saved IR is rebuilt (and a second mismatch
raises). On the default model the rollout of K = 8 candidates from one history runs about 2.4x faster than
torch eager (docs/benchmarks.md).
"""
from __future__ import annotations

import hashlib
import re
import tempfile
from pathlib import Path

import numpy as np
import torch
from torch import nn

from socialwm.encoders.runtime import PROBE_RTOL, cached_ir, compile_cpu
from socialwm.planner.imagine import shared_rollout


class _Rollout(nn.Module):
    def __init__(self, wm):
        super().__init__()
        self.wm = wm

    def forward(self, z_ctx, a_ctx, a_future):
        return shared_rollout(self.wm, z_ctx, a_ctx, a_future)


def weights_key(wm) -> str:
    """A hash of the world model's config and weights (what the saved IR depends on)."""
    h = hashlib.sha256(repr(wm.cfg).encode())
    for name, t in sorted(wm.state_dict().items()):
        h.update(name.encode())
        h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()[:16]


def _probe(wm, tc: int, h: int, b: int = 2, k: int = 3):
    g = torch.Generator().manual_seed(tc)
    m, d = wm.cfg.tokens, wm.cfg.dim
    lo, hi = wm.actions.low.float(), wm.actions.high.float()
    z = torch.randn(b, tc, m, d, generator=g)
    a = lo + (hi - lo) * torch.rand(b, tc - 1, 3, generator=g)
    f = lo + (hi - lo) * torch.rand(b, k, h, 3, generator=g)
    return z, a, f


class OpenVINORollout:
    """Callable (z_ctx (B, Tc, M, D), a_ctx (B, Tc-1, 3), a_future (B, K, H, 3)) -> (B, K, H, M, D), like
    `shared_rollout(wm, ...)` (module docstring); compiled per context length and intra-op thread count, and
    for one history (B = 1) per candidate count too."""

    def __init__(self, wm):
        import openvino as ov

        for p in wm.parameters():
            if p.dtype != torch.float32 or p.device.type != "cpu":
                raise ValueError("planner.rollout_runtime 'openvino' needs the world model in float32 on the CPU "
                                 f"(got {p.dtype} on {p.device}); use rollout_runtime: torch")
        self.wm, self.core = wm.eval(), ov.Core()
        version = re.sub(r"[^0-9A-Za-z.]+", "_", ov.__version__)
        self.dir = Path(tempfile.gettempdir()) / "socialwm_openvino" / f"rollout_{weights_key(wm)}_ov{version}"
        self.models: dict[tuple[int, int], object] = {}           # (Tc, H) -> checked model
        self.requests: dict[tuple, object] = {}

    def _convert(self, tc: int, h: int):
        import openvino as ov

        z, a, f = _probe(self.wm, tc, h)
        b, k = torch.export.Dim("histories", min=1, max=2 ** 16), torch.export.Dim("candidates", min=1, max=2 ** 16)
        with torch.no_grad():
            program = torch.export.export(_Rollout(self.wm).eval(), (z, a, f),
                                          dynamic_shapes=({0: b}, {0: b}, {0: b, 1: k}))
            return ov.convert_model(program)

    def _model(self, tc: int, h: int, threads: int):
        """The (context length, horizon)'s model, checked against torch eager on a probe the first time (a
        mismatch rebuilds the saved IR once, then raises); the check's request serves the batches at `threads`."""
        model = self.models.get((tc, h))
        if model is not None:
            return model
        z, a, f = _probe(self.wm, tc, h)
        with torch.inference_mode():
            want = shared_rollout(self.wm, z, a, f)
        for attempt in range(2):
            model = cached_ir(self.dir / f"tc{tc}_h{h}", lambda: self._convert(tc, h), self.core, rebuild=attempt > 0)
            request = compile_cpu(self.core, model, threads)
            err = float((self._infer(request, z, a, f) - want).abs().max() / want.abs().max().clamp_min(1e-12))
            if err <= PROBE_RTOL:
                self.models[(tc, h)] = model
                self.requests[(tc, h, threads, None)] = request
                return model
        raise RuntimeError(f"the OpenVINO rollout (Tc={tc}) differs from torch eager by {err:.2e} (relative) "
                           f"> {PROBE_RTOL}; use planner.rollout_runtime: torch")

    @staticmethod
    def _infer(request, z, a, f) -> torch.Tensor:
        out = request.infer({0: z.detach().float().contiguous().numpy(), 1: a.detach().float().contiguous().numpy(),
                             2: f.detach().float().contiguous().numpy()})
        return torch.from_numpy(np.array(out[0]))                     # a copy: the request reuses its buffers

    def __call__(self, z_ctx: torch.Tensor, a_ctx: torch.Tensor, a_future: torch.Tensor) -> torch.Tensor:
        if a_ctx.shape[1] != z_ctx.shape[1] - 1:
            raise ValueError(f"a_ctx must hold Tc-1={z_ctx.shape[1] - 1} actions, got {a_ctx.shape[1]}")
        tc, h, threads = int(z_ctx.shape[1]), int(a_future.shape[2]), torch.get_num_threads()
        # one history (the per-episode runner, the latency figure): compiled for its exact shape (about 25%
        # faster than the dynamic model at K = 8); batches of histories: the dynamic model
        static = tuple(a_future.shape[:2]) if z_ctx.shape[0] == 1 else None
        key = (tc, h, threads, static)
        request = self.requests.get(key)
        if request is None:
            model = self._model(tc, h, threads)
            request = self.requests.get(key)                                # the check's, for batches
            if request is None:
                if static is not None:
                    model = model.clone()
                    model.reshape({model.inputs[0]: list(z_ctx.shape), model.inputs[1]: list(a_ctx.shape),
                                   model.inputs[2]: list(a_future.shape)})
                request = self.requests[key] = compile_cpu(self.core, model, threads)
        return self._infer(request, z_ctx, a_ctx, a_future).to(z_ctx.dtype)
