"""The input checks every tracker backend shares."""

from __future__ import annotations

import numpy as np

from vista_exp.errors import VistaError


def check_inputs(frames: np.ndarray, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise VistaError(
            f"frames must be uint8 [T, H, W, 3], got {frames.dtype}{list(frames.shape)}",
            "pass RGB video frames as stored by the episode store (uint8, channels last)",
        )
    queries = np.asarray(queries, np.float32)
    if queries.ndim != 2 or queries.shape[1] != 3:
        raise VistaError(
            f"query points must be [N, 3] rows of (t, x, y), got {list(queries.shape)}",
            "stack the query frame index and pixel coordinates per point",
        )
    if len(queries) and not (0 <= queries[:, 0].min() and queries[:, 0].max() < frames.shape[0]):
        raise VistaError(
            f"query frames must lie in [0, {frames.shape[0]}), got {queries[:, 0].min()}..{queries[:, 0].max()}",
            "index query frames within the frames passed",
        )
    return frames, queries
