"""The continuous action head of OpenVLA-OFT: parallel decoding, an MLP on the action latents, L1 regression.

The H*D action latents [B, H*D, d] (one per action dimension, read at the placeholder positions of one
forward pass) are grouped per action step, [B, H, D*d], and mapped to that step's D normalized actions.

`kind=residual` (the default) is OpenVLA-OFT's L1 regression head: LayerNorm -> Linear -> ReLU -> two
pre-LayerNorm residual MLP blocks -> LayerNorm -> Linear to D. `kind=mlp4` is the paper's wording, a
4-layer MLP (Linear -> ReLU, three times, then Linear to D). Both have hidden width `hidden` (default d).
"""

from __future__ import annotations

import torch
from torch import nn

HEAD_KINDS = ("residual", "mlp4")


class ResidualBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.norm, self.fc, self.act = nn.LayerNorm(width), nn.Linear(width, width), nn.ReLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.act(self.fc(self.norm(x)))


class OFTActionHead(nn.Module):
    def __init__(self, latent_dim: int, action_dim: int, hidden: int | None = None, kind: str = "residual"):
        super().__init__()
        if kind not in HEAD_KINDS:
            raise ValueError(f"head.mlp must be one of {HEAD_KINDS}, not {kind!r}")
        hidden = int(hidden or latent_dim)
        self.action_dim = action_dim
        width = latent_dim * action_dim
        if kind == "residual":
            self.net = nn.Sequential(
                nn.LayerNorm(width),
                nn.Linear(width, hidden),
                nn.ReLU(),
                ResidualBlock(hidden),
                ResidualBlock(hidden),
                nn.LayerNorm(hidden),
                nn.Linear(hidden, action_dim),
            )
        else:
            self.net = nn.Sequential(
                nn.Linear(width, hidden),
                nn.ReLU(),
                nn.Linear(hidden, hidden),
                nn.ReLU(),
                nn.Linear(hidden, hidden),
                nn.ReLU(),
                nn.Linear(hidden, action_dim),
            )

    def forward(self, latents: torch.Tensor) -> torch.Tensor:
        """latents [B, H*D, d] -> normalized actions [B, H, D]."""
        b, m, d = latents.shape
        return self.net(latents.reshape(b, m // self.action_dim, self.action_dim * d))
