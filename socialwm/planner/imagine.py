"""Imagine K candidate chunks from one shared history, computing what the candidates share once.

`WorldModel.rollout` takes a batch of histories; the planner gives it K copies of one. With the
predictor causal across frames, a frame's hidden states depend only on earlier frames, so the
history frames before 'now' (their latents and the actions issued at them are the same for every
candidate) have the same states at every layer for all K. Only 'now' (conditioned on the
candidate's first action) and the imagined frames differ. `shared_rollout` runs the shared frames
at batch 1 and the candidates' frames at batch K, attending to the shared keys and values. Over an
H = T = 4 rollout this is 86 frame passes instead of 128 at K = 8. Each step keeps only the window's
last frame, so the last block computes its keys and values for every frame but its queries, attention
output and MLP for that frame alone. The result equals `rollout` on the expanded history up to float
rounding (tests/test_planner.py).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F

from socialwm.wm.model import WorldModel, gate, modulate


def _frames(pred, z: torch.Tensor, a_norm: torch.Tensor, pos0: int):
    """Tokens (B, t*M, D) of frames at window positions pos0.., and their condition (B, t, D) or None."""
    b, t, m, d = z.shape
    emb = pred.action_emb(a_norm)
    x = z + pred.frame_pos[pos0:pos0 + t, None, :] + pred.token_pos[None, :, :]
    if not pred.adaln:
        x = pred.in_proj(torch.cat([x, emb[:, :, None, :].expand(b, t, m, emb.shape[-1])], dim=-1))
        emb = None
    return x.reshape(b, t * m, d), emb


def _qkv(attn, x):
    b, n, d = x.shape
    return attn.qkv(x).view(b, n, 3, attn.heads, d // attn.heads).permute(2, 0, 3, 1, 4)


def _attend(attn, q, k, v, mask):
    b, h, n, e = q.shape
    y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    return attn.proj(y.transpose(1, 2).reshape(b, n, h * e))


def _masks(pred, s: int, u: int, device):
    """Causal masks: shared frames among themselves (S*M, S*M); own frames (U*M) over [shared, own]."""
    m = pred.cfg.tokens
    full = pred.causal_mask(s + u, device)
    return full[:s * m, :s * m], full[s * m:]


def _block(blk, xs, cs, xo, co, mask_s, mask_o, last_m: int = 0):
    """One predictor block over shared tokens xs (1, S*M, D) (or None) and own tokens xo (B, U*M, D).
    last_m > 0: only the last frame's M = last_m tokens come out, (None, (B, M, D)); the other frames
    still give their keys and values, but their attention outputs and MLPs are skipped."""
    b = xo.shape[0]
    if blk.adaln:
        ms = blk.modulation(cs).chunk(6, dim=-1) if xs is not None else None
        mo = blk.modulation(co).chunk(6, dim=-1)
        hs = modulate(blk.norm1(xs), ms[0], ms[1]) if xs is not None else None
        ho = modulate(blk.norm1(xo), mo[0], mo[1])
    else:
        hs = blk.norm1(xs) if xs is not None else None
        ho = blk.norm1(xo)
    qo, ko, vo = _qkv(blk.attn, ho)
    if xs is not None:
        qs, ks, vs = _qkv(blk.attn, hs)
        ys = None if last_m else _attend(blk.attn, qs, ks, vs, mask_s)
        ko = torch.cat([ks.expand(b, *ks.shape[1:]), ko], dim=2)
        vo = torch.cat([vs.expand(b, *vs.shape[1:]), vo], dim=2)
    if last_m:                                 # the last frame's queries, mask rows and conditions
        qo, mask_o, xo, xs = qo[:, :, -last_m:], mask_o[-last_m:], xo[:, -last_m:], None
        if blk.adaln:
            mo = [c[:, -1:] for c in mo]
    yo = _attend(blk.attn, qo, ko, vo, mask_o)
    if blk.adaln:
        if xs is not None:
            xs = xs + gate(ms[2], ys)
            xs = xs + gate(ms[5], blk.mlp(modulate(blk.norm2(xs), ms[3], ms[4])))
        xo = xo + gate(mo[2], yo)
        xo = xo + gate(mo[5], blk.mlp(modulate(blk.norm2(xo), mo[3], mo[4])))
    else:
        if xs is not None:
            xs = xs + ys
            xs = xs + blk.mlp(blk.norm2(xs))
        xo = xo + yo
        xo = xo + blk.mlp(blk.norm2(xo))
    return xs, xo


def _predict_last(wm: WorldModel, zs, as_, zo, ao) -> torch.Tensor:
    """The predictor's output for the window's last frame (B, 1, M, D); the window is the shared frames
    zs (1, S, M, D) (S may be 0) with their normalised actions as_, then the own frames zo (B, U, M, D), ao."""
    pred = wm.predictor
    s, (b, u, m, d) = zs.shape[1], zo.shape
    xo, co = _frames(pred, zo, ao, s)
    xs, cs = _frames(pred, zs, as_, 0) if s else (None, None)
    mask_s, mask_o = _masks(pred, s, u, zo.device)
    last = len(pred.blocks) - 1
    for i, blk in enumerate(pred.blocks):
        xs, xo = _block(blk, xs, cs, xo, co, mask_s, mask_o, last_m=m if i == last else 0)
    x = pred.norm(xo)                                                   # (B, M, D): the last frame
    if pred.adaln:
        shift, scale = pred.final_modulation(co[:, -1:]).chunk(2, dim=-1)
        x = modulate(x, shift, scale)
    return zo[:, -1:] + pred.head(x).reshape(b, 1, m, d)


def shared_rollout(wm: WorldModel, z_ctx: torch.Tensor, a_ctx: torch.Tensor, a_future: torch.Tensor) -> torch.Tensor:
    """`wm.rollout` of K chunks from one history: z_ctx (Tc, M, D) observed latents (the last is 'now'),
    a_ctx (Tc-1, 3) the actions between them, a_future (K, H, 3) the candidates (physical units).
    Returns z_future (K, H, M, D)."""
    tc = z_ctx.shape[0]
    if a_ctx.shape[0] != tc - 1:
        raise ValueError(f"a_ctx must hold Tc-1={tc - 1} actions, got {a_ctx.shape[0]}")
    k_cand, h = a_future.shape[:2]
    t_max = wm.cfg.history_len
    norm = wm.actions.normalize
    shared_z, shared_a = z_ctx[None, :tc - 1], norm(a_ctx)[None]          # frames 0..Tc-2: every candidate's
    own_z = z_ctx[None, tc - 1:].expand(k_cand, 1, *z_ctx.shape[1:])       # 'now' and the imagined frames
    own_a = norm(a_future)
    future = []
    for step in range(h):
        hi = tc + step                                                     # the window is frames [lo, hi)
        lo = max(0, hi - t_max)
        n_shared = max(0, tc - 1 - lo)
        zs, as_ = shared_z[:, lo:lo + n_shared], shared_a[:, lo:lo + n_shared]
        first_own = max(lo, tc - 1) - (tc - 1)
        zo, ao = own_z[:, first_own:], own_a[:, first_own:step + 1]
        z_next = _predict_last(wm, zs, as_, zo, ao)
        future.append(z_next)
        own_z = torch.cat([own_z, z_next], dim=1)
    return torch.cat(future, dim=1)


def imagine_candidates(wm, z_hist: torch.Tensor, a_hist: torch.Tensor, chunks: torch.Tensor) -> torch.Tensor:
    """(K, H, M, D) imagined latents of K chunks from one history: `shared_rollout` for a WorldModel,
    the model's own `rollout` on K copies of the history for anything else with that vocabulary."""
    if isinstance(wm, WorldModel):
        return shared_rollout(wm, z_hist, a_hist, chunks)
    n = chunks.shape[0]
    return wm.rollout(z_hist.expand(n, *z_hist.shape), a_hist.expand(n, *a_hist.shape), chunks)
