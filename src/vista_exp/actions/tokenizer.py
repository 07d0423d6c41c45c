"""OpenVLA's action tokenizer: 256 uniform bins over [-1, 1] mapped onto the last ids of the vocabulary."""

from __future__ import annotations

import numpy as np
import torch

ArrayLike = np.ndarray | torch.Tensor


class ActionTokenizer:
    """Discretize normalized actions into token ids and back, exactly as OpenVLA does.

    encode: clip to [-1, 1], d = digitize(a, linspace(-1, 1, n_bins)) in 1..n_bins, id = vocab_size - d.
    decode: i = clip(vocab_size - id - 1, 0, n_bins - 2), a = bin_centers[i] (n_bins - 1 centers).

    Both accept numpy arrays or torch tensors of any leading shape and return the same kind.
    With vocab_size=32000 the action ids are 31744..31999.
    """

    def __init__(self, vocab_size: int, n_bins: int = 256):
        if vocab_size <= n_bins:
            raise ValueError(f"vocab_size ({vocab_size}) must exceed n_bins ({n_bins})")
        self.vocab_size = int(vocab_size)
        self.n_bins = int(n_bins)
        self.bins = np.linspace(-1.0, 1.0, self.n_bins)
        self.bin_centers = (self.bins[:-1] + self.bins[1:]) / 2.0
        self._bins_t = torch.from_numpy(self.bins)
        self._centers_t = torch.from_numpy(self.bin_centers)

    @property
    def first_id(self) -> int:
        """Smallest id an encoded action can take."""
        return self.vocab_size - self.n_bins

    def is_action_id(self, ids: ArrayLike) -> ArrayLike:
        return (ids >= self.first_id) & (ids < self.vocab_size)

    def encode(self, actions: ArrayLike) -> ArrayLike:
        """actions [..., D] float in normalized units -> ids [..., D] int64."""
        if isinstance(actions, torch.Tensor):
            a = actions.detach().to(torch.float64).clamp(-1.0, 1.0)
            # bucketize(right=True) is numpy's digitize for increasing bins: bins[i-1] <= x < bins[i]
            d = torch.bucketize(a, self._bins_t.to(a.device), right=True)
            return (self.vocab_size - d).to(torch.long)
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        return (self.vocab_size - np.digitize(a, self.bins)).astype(np.int64)

    def decode(self, ids: ArrayLike) -> ArrayLike:
        """ids [..., D] -> actions [..., D] at bin centers (float32 for tensors, float64 for arrays)."""
        if isinstance(ids, torch.Tensor):
            idx = (self.vocab_size - ids.long() - 1).clamp(0, self.n_bins - 2)
            return self._centers_t.to(ids.device)[idx].to(torch.float32)
        idx = np.clip(self.vocab_size - np.asarray(ids, dtype=np.int64) - 1, 0, self.n_bins - 2)
        return self.bin_centers[idx]
