"""DINOv2 ViT-S/14 (the paper's encoder) in plain torch, loading the official checkpoint strictly.

The checkpoint is the official DINOv2 release's ViT-S/14 pretrained backbone
(``dinov2_vits14_pretrain.pth``) with its key names: cls_token, pos_embed (1, 1370, 384),
mask_token, patch_embed.proj.*, blocks.N.{norm1, attn.qkv, attn.proj, ls1.gamma, norm2, mlp.fc1,
mlp.fc2, ls2.gamma}, norm.*. It cannot be downloaded here: put the file at the configured path.
Outputs follow the release's ``forward_features``: final-LayerNorm'd patch tokens (CLS excluded)
pooled to M for the patch variant, the normed CLS token for the global variant.
"""
from __future__ import annotations

import math
import os

import torch
import torch.nn.functional as F
from torch import nn

from socialwm.errors import PipelineError

from .base import FrozenEncoder, file_sha256

EMBED_DIM = 384
DEPTH = 12
HEADS = 6
PATCH = 14
MLP_RATIO = 4
PRETRAIN_GRID = 37  # pos_embed was trained at 518 x 518 = 37 x 37 patches
INTERPOLATE_OFFSET = 0.1  # as the release: avoids floating-point error in the bicubic scale factor
DINOV2_SOURCE = ("the official DINOv2 release (facebookresearch/dinov2), ViT-S/14 pretrained backbone "
                 "'dinov2_vits14_pretrain.pth' (https://dl.fbaipublicfiles.com/dinov2/dinov2_vits14/"
                 "dinov2_vits14_pretrain.pth)")


class MissingCheckpointError(PipelineError, FileNotFoundError):
    """The DINOv2 checkpoint file is not where the config says it is."""


class PatchEmbed(nn.Module):
    def __init__(self):
        super().__init__()
        self.proj = nn.Conv2d(3, EMBED_DIM, kernel_size=PATCH, stride=PATCH)

    def forward(self, x):  # (B,3,H,W) -> (B, H/14 * W/14, C)
        return self.proj(x).flatten(2).transpose(1, 2)


class Attention(nn.Module):
    def __init__(self):
        super().__init__()
        self.qkv = nn.Linear(EMBED_DIM, 3 * EMBED_DIM, bias=True)
        self.proj = nn.Linear(EMBED_DIM, EMBED_DIM, bias=True)

    def forward(self, x):
        B, N, C = x.shape
        q, k, v = self.qkv(x).reshape(B, N, 3, HEADS, C // HEADS).permute(2, 0, 3, 1, 4)
        x = F.scaled_dot_product_attention(q, k, v)  # scale = head_dim ** -0.5
        return self.proj(x.transpose(1, 2).reshape(B, N, C))


class Mlp(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc1 = nn.Linear(EMBED_DIM, MLP_RATIO * EMBED_DIM)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(MLP_RATIO * EMBED_DIM, EMBED_DIM)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class LayerScale(nn.Module):
    def __init__(self):
        super().__init__()
        self.gamma = nn.Parameter(torch.ones(EMBED_DIM))

    def forward(self, x):
        return x * self.gamma


class Block(nn.Module):
    def __init__(self):
        super().__init__()
        self.norm1 = nn.LayerNorm(EMBED_DIM, eps=1e-6)
        self.attn = Attention()
        self.ls1 = LayerScale()
        self.norm2 = nn.LayerNorm(EMBED_DIM, eps=1e-6)
        self.mlp = Mlp()
        self.ls2 = LayerScale()

    def forward(self, x):
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class VisionTransformerS14(nn.Module):
    """ViT-S/14 with the release's parameter names (a state dict loads with strict=True)."""

    def __init__(self):
        super().__init__()
        self.patch_embed = PatchEmbed()
        self.cls_token = nn.Parameter(torch.zeros(1, 1, EMBED_DIM))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + PRETRAIN_GRID ** 2, EMBED_DIM))
        self.mask_token = nn.Parameter(torch.zeros(1, EMBED_DIM))  # unused at inference, kept for strict load
        self.blocks = nn.ModuleList([Block() for _ in range(DEPTH)])
        self.norm = nn.LayerNorm(EMBED_DIM, eps=1e-6)
        nn.init.trunc_normal_(self.pos_embed, std=0.02)
        nn.init.normal_(self.cls_token, std=1e-6)

    def interpolate_pos_encoding(self, h_patches: int, w_patches: int) -> torch.Tensor:
        """pos_embed (1, 1+37*37, C) -> (1, 1+h*w, C), patch part resized bicubically."""
        n = self.pos_embed.shape[1] - 1
        if n == h_patches * w_patches and h_patches == w_patches:
            return self.pos_embed
        side = math.isqrt(n)
        pos = self.pos_embed.float()
        grid = pos[:, 1:].reshape(1, side, side, EMBED_DIM).permute(0, 3, 1, 2)
        grid = F.interpolate(grid, mode="bicubic", antialias=False,
                             scale_factor=((h_patches + INTERPOLATE_OFFSET) / side,
                                           (w_patches + INTERPOLATE_OFFSET) / side))
        assert grid.shape[-2:] == (h_patches, w_patches), grid.shape
        grid = grid.permute(0, 2, 3, 1).reshape(1, h_patches * w_patches, EMBED_DIM)
        return torch.cat([pos[:, :1], grid], dim=1).to(self.pos_embed.dtype)

    def forward_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
        """x (B,3,H,W), H and W multiples of 14 -> (normed CLS (B,C), normed patches (B,h*w,C), (h,w))."""
        B, _, H, W = x.shape
        h, w = H // PATCH, W // PATCH
        tokens = self.patch_embed(x)
        tokens = torch.cat([self.cls_token.expand(B, -1, -1).to(tokens.dtype), tokens], dim=1)
        tokens = tokens + self.interpolate_pos_encoding(h, w).to(tokens.dtype)
        for block in self.blocks:
            tokens = block(tokens)
        tokens = self.norm(tokens)
        return tokens[:, 0], tokens[:, 1:], (h, w)


def load_dinov2_state_dict(path: str) -> dict:
    """Read the official checkpoint; MissingCheckpointError says where it goes and where it comes from."""
    if not os.path.isfile(path):
        raise MissingCheckpointError(
            f"DINOv2 checkpoint not found at '{path}' (encoder.dinov2_checkpoint). Put {DINOV2_SOURCE} "
            f"at that path, or choose encoder.name: efficientnet_lite0.")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and "model" in state and "cls_token" not in state:
        state = state["model"]
    return state


class DinoV2ViTS14Encoder(FrozenEncoder):
    """tokens (B, M, 384) from the (S/14)^2 patch grid; global = CLS (B, 384)."""

    name = "dinov2_vits14"
    dim = EMBED_DIM

    def __init__(self, tokens: int = 16, image_size: int = 224,
                 checkpoint: str | None = "checkpoints/dinov2_vits14_pretrain.pth"):
        super().__init__(tokens, image_size)
        if image_size % PATCH:
            raise ValueError(f"dinov2_vits14 image_size={image_size} must be a multiple of {PATCH}")
        self.vit = VisionTransformerS14()
        if checkpoint is not None:  # None: random init (tests only)
            state = load_dinov2_state_dict(checkpoint)
            try:
                self.vit.load_state_dict(state, strict=True)
            except RuntimeError as err:
                raise RuntimeError(f"{checkpoint}: not an official DINOv2 ViT-S/14 backbone state dict: {err}") from err
            self.weights_path = checkpoint
            self.weights_sha256 = file_sha256(checkpoint)
        self.freeze()

    def backbone(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        cls, patches, (h, w) = self.vit.forward_features(x)
        grid = patches.transpose(1, 2).reshape(x.shape[0], EMBED_DIM, h, w)
        return grid, cls
