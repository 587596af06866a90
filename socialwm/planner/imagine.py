"""Imagine K candidate chunks from each of B histories, computing what a history's candidates share once.

`WorldModel.rollout` takes a batch of histories; the planner gives it K copies of each. With the
predictor causal across frames, a frame's hidden states depend only on earlier frames, so the
history frames before 'now' (their latents and the actions issued at them are the same for every
candidate) have the same states at every layer for all K. Only 'now' (conditioned on the
candidate's first action) and the imagined frames differ. `shared_rollout` runs the shared frames
at batch B (one per history) and the candidates' frames at batch B x K, attending to their history's
shared keys and values (B episodes stepped in lockstep share one forward). Over an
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
    """One predictor block over shared tokens xs (B, S*M, D) (or None) and own tokens xo (B*K, U*M, D),
    the K candidates of history b in rows b*K..b*K+K-1.
    last_m > 0: only the last frame's M = last_m tokens come out, (None, (B, M, D)); the other frames
    still give their keys and values, but their attention outputs and MLPs are skipped."""
    reps = xo.shape[0] // (xs.shape[0] if xs is not None else 1)      # K candidates per history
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
        ko = torch.cat([ks.repeat_interleave(reps, dim=0), ko], dim=2)
        vo = torch.cat([vs.repeat_interleave(reps, dim=0), vo], dim=2)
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
    """The predictor's output for the window's last frame (B*K, 1, M, D); the window is the shared frames
    zs (B, S, M, D) (S may be 0) with their normalised actions as_, then the own frames zo (B*K, U, M, D), ao."""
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
    """`wm.rollout` of K chunks from each of B histories of one length: z_ctx (B, Tc, M, D) observed
    latents (the last is 'now'), a_ctx (B, Tc-1, 3) the actions between them, a_future (B, K, H, 3) the
    candidates (physical units). Returns z_future (B, K, H, M, D)."""
    tc = z_ctx.shape[1]
    if a_ctx.shape[1] != tc - 1:
        raise ValueError(f"a_ctx must hold Tc-1={tc - 1} actions, got {a_ctx.shape[1]}")
    b, k_cand, h = a_future.shape[:3]
    t_max = wm.cfg.history_len
    norm = wm.actions.normalize
    shared_z, shared_a = z_ctx[:, :tc - 1], norm(a_ctx)                  # frames 0..Tc-2: every candidate's
    own_z = z_ctx[:, tc - 1:].repeat_interleave(k_cand, dim=0)            # 'now' and the imagined frames
    own_a = norm(a_future).reshape(b * k_cand, h, 3)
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
    return torch.cat(future, dim=1).reshape(b, k_cand, h, *z_ctx.shape[2:])


def imagine_candidates(wm, z_hist: torch.Tensor, a_hist: torch.Tensor, chunks: torch.Tensor) -> torch.Tensor:
    """(B, K, H, M, D) imagined latents of K chunks (B, K, H, 3) from each of B histories of one length
    (z_hist (B, Tc, M, D), a_hist (B, Tc-1, 3)): `shared_rollout` for a WorldModel, the model's own
    `rollout` on K copies of each history for anything else with that vocabulary."""
    if isinstance(wm, WorldModel):
        return shared_rollout(wm, z_hist, a_hist, chunks)
    b, k = chunks.shape[:2]
    out = wm.rollout(z_hist.repeat_interleave(k, dim=0), a_hist.repeat_interleave(k, dim=0), chunks.flatten(0, 1))
    return out.reshape(b, k, *out.shape[1:])
