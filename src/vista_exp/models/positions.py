"""Position ids for left-padded batches (every forward pass of the VLA and its heads uses them)."""

from __future__ import annotations

import torch


def position_ids(attention_mask: torch.Tensor) -> torch.Tensor:
    """Positions that restart at 0 after left padding: attention_mask [B, L] -> [B, L]."""
    return (attention_mask.long().cumsum(-1) - 1).clamp(min=0)
