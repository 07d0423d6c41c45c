"""Per-frame track sampling (paper section 4.1): from the segment whose first half holds frame t,
take the active tracks from t over the next L frames and sample n of them.
"""

from __future__ import annotations

import numpy as np


def frame_tracks(
    seg_tracks: np.ndarray,
    seg_visible: np.ndarray,
    active: np.ndarray,
    seg_start: int,
    t: int,
    length: int,
    n: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """seg_tracks [N, S, 2] and seg_visible [N, S] over a segment starting at frame seg_start; active [N] from
    `active_track_mask` over the whole segment. Returns points [k, L', 2] and visibility [k, L'] with
    k = min(n, number of active tracks) (0 flags a frame with none) and L' = min(length, frames left in the segment).
    """
    offset = t - seg_start
    if not 0 <= offset < seg_tracks.shape[1]:
        raise IndexError(f"frame {t} is outside the segment starting at {seg_start} of {seg_tracks.shape[1]} frames")
    end = min(offset + length, seg_tracks.shape[1])
    candidates = np.flatnonzero(active & seg_visible[:, offset])  # a track must be seen where it is drawn from
    pick = candidates if len(candidates) <= n else np.sort(rng.choice(candidates, size=n, replace=False))
    return seg_tracks[pick, offset:end], seg_visible[pick, offset:end]
