"""The paper's active-track filters (appendix "Visual Track Generation").

Over the tracked interval, with frame-to-frame displacements d_t = |p_{t+1} - p_t| (L1 in pixels, the
"L1 moving distances" of the paper's method section), a point is kept only if
  - its mean displacement is at least `min_mean_disp` (2 px): not static;
  - it moves more than `min_mean_disp` px in at least `min_moving_frac` (1/4) of the steps: consistently moving;
  - no single step exceeds `max_jump` (10 px): no spurious jump.
Steps where either end is invisible are left out; a point with no visible step is inactive.
"""

from __future__ import annotations

import numpy as np


def step_displacements(tracks: np.ndarray, norm: str = "l1") -> np.ndarray:
    """tracks [N, T, 2] (x, y) -> displacements [N, T-1] in pixels."""
    d = np.diff(np.asarray(tracks, dtype=np.float64), axis=1)
    if norm == "l1":
        return np.abs(d).sum(-1)
    if norm == "l2":
        return np.linalg.norm(d, axis=-1)
    raise ValueError(f"norm must be 'l1' or 'l2', not {norm!r}")


def active_track_mask(
    tracks: np.ndarray,
    visible: np.ndarray | None = None,
    min_mean_disp: float = 2.0,
    min_moving_frac: float = 0.25,
    max_jump: float = 10.0,
    norm: str = "l1",
) -> np.ndarray:
    """bool [N]: which of the tracks [N, T, 2] (visibility [N, T]) pass all three filters."""
    tracks = np.asarray(tracks)
    if tracks.ndim != 3 or tracks.shape[-1] != 2:
        raise ValueError(f"tracks must be [N, T, 2], got {tracks.shape}")
    n, t = tracks.shape[:2]
    if t < 2:
        return np.zeros(n, bool)
    disp = step_displacements(tracks, norm)
    valid = np.ones_like(disp, bool) if visible is None else (np.asarray(visible[:, 1:], bool) & np.asarray(visible[:, :-1], bool))
    steps = valid.sum(1)
    has = steps > 0
    denom = np.maximum(steps, 1)
    mean = np.where(valid, disp, 0.0).sum(1) / denom
    moving = (np.where(valid, disp, 0.0) > min_mean_disp).sum(1) / denom
    jump = np.where(valid, disp, 0.0).max(1) > max_jump
    return has & (mean >= min_mean_disp) & (moving >= min_moving_frac) & ~jump
