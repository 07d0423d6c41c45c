"""The vision transformers of OpenVLA's fused backbone, with timm's semantics and parameter names.

OpenVLA-7B's checkpoint stores two timm ViTs (facts section 10): DINOv2 ViT-L/14 with 4 register tokens
and SigLIP SO400M/14. What they compute, written out here so neither timm nor torchvision is needed:

    x = patch_embed.proj(image)                    conv, kernel = stride = patch   -> [B, P, dim]
    x = x + pos_embed, then [cls, reg] prepended   (no_embed_class: positions for patches only)
    x = blocks[i](x)                               pre-norm: x + ls1(attn(norm1(x))); x + ls2(mlp(norm2(x)))
    features = output of the second-to-last block, prefix (cls + register) tokens dropped, no final norm

attn: fused qkv with bias, scaled dot-product attention over all tokens, proj; mlp: fc1, exact GELU, fc2;
LayerNorm eps 1e-6; ls1/ls2: LayerScale (`scale_factor`, DINOv2) or identity (SigLIP). The last block,
the final `norm` and SigLIP's attention-pool head (`attn_pool`) are in the checkpoint but never run:
they are kept (so a checkpoint loads and saves whole) and frozen (so nothing trains without a gradient).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
import torch.utils.checkpoint
from torch import nn


@dataclass(frozen=True)
class ViTSpec:
    """One tower's shape. patches = (image_size / patch)^2."""

    dim: int
    depth: int
    heads: int
    mlp: int
    patch: int = 14
    image_size: int = 224
    class_token: bool = False
    reg_tokens: int = 0
    layer_scale: bool = False
    no_embed_class: bool = False
    attn_pool: bool = False
    eps: float = 1e-6

    @property
    def patches(self) -> int:
        return (self.image_size // self.patch) ** 2

    @property
    def prefix_tokens(self) -> int:
        return int(self.class_token) + self.reg_tokens


# The towers of the released checkpoint, by timm model id (config.json's timm_model_ids).
TIMM_TOWERS = {
    "vit_large_patch14_reg4_dinov2.lvd142m": ViTSpec(
        1024, 24, 16, 4096, class_token=True, reg_tokens=4, layer_scale=True, no_embed_class=True
    ),
    "vit_so400m_patch14_siglip_224": ViTSpec(1152, 27, 16, 4304, attn_pool=True),
}


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        return self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, d))


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int):
        super().__init__()
        self.fc1, self.fc2 = nn.Linear(dim, hidden), nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class LayerScale(nn.Module):
    def __init__(self, dim: int, init: float = 1e-5):
        super().__init__()
        self.scale_factor = nn.Parameter(torch.full((dim,), init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.scale_factor


class Block(nn.Module):
    def __init__(self, s: ViTSpec):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(s.dim, eps=s.eps), nn.LayerNorm(s.dim, eps=s.eps)
        self.attn, self.mlp = Attention(s.dim, s.heads), Mlp(s.dim, s.mlp)
        self.ls1 = LayerScale(s.dim) if s.layer_scale else nn.Identity()
        self.ls2 = LayerScale(s.dim) if s.layer_scale else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class AttentionPoolHead(nn.Module):
    """SigLIP's attention-pool head, as stored (latent, q, kv, proj, norm, mlp); the backbone never runs it."""

    def __init__(self, s: ViTSpec):
        super().__init__()
        self.latent = nn.Parameter(torch.zeros(1, 1, s.dim))
        self.q, self.kv, self.proj = nn.Linear(s.dim, s.dim), nn.Linear(s.dim, 2 * s.dim), nn.Linear(s.dim, s.dim)
        self.norm = nn.LayerNorm(s.dim, eps=s.eps)
        self.mlp = Mlp(s.dim, s.mlp)


class PatchEmbed(nn.Module):
    def __init__(self, s: ViTSpec):
        super().__init__()
        self.proj = nn.Conv2d(3, s.dim, kernel_size=s.patch, stride=s.patch)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)


class ViT(nn.Module):
    """forward(images [B, 3, S, S]) -> the second-to-last block's patch tokens [B, P, dim]."""

    def __init__(self, s: ViTSpec):
        super().__init__()
        if s.depth < 2:
            raise ValueError(f"a tower needs at least 2 blocks (its features are the second-to-last block's), not {s.depth}")
        self.spec = s
        self.patch_embed = PatchEmbed(s)
        if s.class_token:
            self.cls_token = nn.Parameter(torch.zeros(1, 1, s.dim))
        if s.reg_tokens:
            self.reg_token = nn.Parameter(torch.zeros(1, s.reg_tokens, s.dim))
        positions = s.patches if s.no_embed_class else s.patches + s.prefix_tokens
        self.pos_embed = nn.Parameter(torch.randn(1, positions, s.dim) * 0.02)
        self.blocks = nn.ModuleList(Block(s) for _ in range(s.depth))
        self.norm = nn.LayerNorm(s.dim, eps=s.eps)
        if s.attn_pool:
            self.attn_pool = AttentionPoolHead(s)
        for name in self.unused_names():
            self.get_submodule(name).requires_grad_(False)
        # transformers' gradient_checkpointing_enable() sets this on every module that has it
        self.gradient_checkpointing = False

    def unused_names(self) -> list[str]:
        """Submodules stored in the checkpoint but never run: the last block, the final norm, the pool head."""
        return [f"blocks.{self.spec.depth - 1}", "norm"] + (["attn_pool"] if self.spec.attn_pool else [])

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.patch_embed(images)
        prefix = [
            t.expand(x.shape[0], -1, -1) for t in (getattr(self, "cls_token", None), getattr(self, "reg_token", None)) if t is not None
        ]
        if self.spec.no_embed_class:
            x = torch.cat([*prefix, x + self.pos_embed], 1)
        else:
            x = torch.cat([*prefix, x], 1) + self.pos_embed
        for block in self.blocks[:-1]:
            if self.gradient_checkpointing and self.training and torch.is_grad_enabled():
                x = torch.utils.checkpoint.checkpoint(block, x, use_reentrant=False)  # recomputed in the backward
            else:
                x = block(x)
        return x[:, self.spec.prefix_tokens :]
