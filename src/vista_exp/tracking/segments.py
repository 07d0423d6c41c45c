"""Which frames are tracked together (appendix "Visual Track Generation").

LIBERO style: overlapping segments of `length` frames every `stride` frames ([0, 32), [16, 48), ...),
each tracked from a grid on its first frame; a frame t uses the segment whose first half holds t,
so at least `length - stride` future frames exist inside it. CALVIN style (`length=None`): the whole
episode is one segment (its annotated episodes have at most 64 frames).
"""

from __future__ import annotations

import numpy as np


def segments(num_frames: int, length: int | None = 32, stride: int = 16) -> list[tuple[int, int]]:
    """[(start, end)) segments covering an episode of `num_frames`; the last ones are cut at the end."""
    if num_frames <= 0:
        return []
    if length is None:
        return [(0, num_frames)]
    if not 0 < stride <= length:
        raise ValueError(f"need 0 < stride <= length, got stride={stride}, length={length}")
    return [(s, min(s + length, num_frames)) for s in range(0, num_frames, stride)]


def segment_for_frame(t: int, num_frames: int, length: int | None = 32, stride: int = 16) -> tuple[int, int]:
    """The segment whose first `stride` frames contain t."""
    if not 0 <= t < num_frames:
        raise IndexError(f"frame {t} outside an episode of {num_frames} frames")
    if length is None:
        return 0, num_frames
    start = (t // stride) * stride
    return start, min(start + length, num_frames)


def grid_points(height: int, width: int, n_side: int = 30) -> np.ndarray:
    """An n_side x n_side grid (N = 900 for 30) of pixel (x, y) points centred in their cells: [N, 2]."""
    xs = (np.arange(n_side) + 0.5) * width / n_side
    ys = (np.arange(n_side) + 0.5) * height / n_side
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], -1).astype(np.float32)
