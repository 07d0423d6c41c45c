"""Random draws with one seeded generator per batch row, so that a row's numbers do not depend on its batch."""

from __future__ import annotations

import torch


def per_row(draw, shape, generator, device=None, dtype=None) -> torch.Tensor:
    """draw(shape) from `generator`, or, given one generator per row (a list), each row [shape[1:]] from its own:
    a row's numbers then do not depend on which other rows share its batch (a batched evaluation draws what
    one environment alone would)."""
    if not isinstance(generator, (list, tuple)):
        return draw(shape, generator=generator, device=device, dtype=dtype)
    if len(generator) != shape[0]:
        raise ValueError(f"{len(generator)} generators for {shape[0]} rows")
    return torch.stack([draw(tuple(shape[1:]), generator=g, dtype=dtype) for g in generator]).to(device)
