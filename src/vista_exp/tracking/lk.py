"""OpenCV pyramidal Lucas-Kanade point tracking with a forward-backward consistency check (CPU).

Interface shared by every tracker backend: frames [T, H, W, 3] uint8 and query points [N, 3] as
(t, x, y) in; tracks [N, T, 2] (x, y pixels) and visibility [N, T] out. Points are tracked forward
and backward in time from their query frame; a step whose backward track lands more than
`fb_threshold` px from where it started marks the point invisible from then on (in that direction).
"""

from __future__ import annotations

import cv2
import numpy as np

from vista_exp.tracking.inputs import check_inputs


class LKTracker:
    def __init__(self, win_size: int = 15, max_level: int = 3, fb_threshold: float = 1.0):
        self.params = dict(
            winSize=(win_size, win_size), maxLevel=max_level, criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
        )
        self.fb_threshold = float(fb_threshold)

    def _step(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Track pts [K, 2] from gray image a to b: (new points [K, 2], consistent [K])."""
        p = pts.reshape(-1, 1, 2).astype(np.float32)
        q, st, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, **self.params)
        back, st_back, _ = cv2.calcOpticalFlowPyrLK(b, a, q, None, **self.params)
        fb = np.linalg.norm((back - p).reshape(-1, 2), axis=1)
        h, w = a.shape
        q = q.reshape(-1, 2)
        inside = (q[:, 0] >= 0) & (q[:, 0] < w) & (q[:, 1] >= 0) & (q[:, 1] < h)
        return q, st.ravel().astype(bool) & st_back.ravel().astype(bool) & (fb < self.fb_threshold) & inside

    needs_oracle = False

    def __call__(self, frames: np.ndarray, queries: np.ndarray, oracle=None) -> tuple[np.ndarray, np.ndarray]:
        frames, queries = check_inputs(frames, queries)
        T, n = frames.shape[0], queries.shape[0]
        gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
        tracks = np.zeros((n, T, 2), np.float32)
        visible = np.zeros((n, T), bool)
        for t0 in np.unique(queries[:, 0].astype(int)):
            idx = np.flatnonzero(queries[:, 0].astype(int) == t0)
            tracks[idx, t0] = queries[idx, 1:]
            visible[idx, t0] = True
            for direction in (1, -1):
                pts, alive = queries[idx, 1:].copy(), np.ones(len(idx), bool)
                t = t0
                while 0 <= t + direction < T:
                    pts, ok = self._step(gray[t], gray[t + direction], pts)
                    t += direction
                    alive &= ok
                    tracks[idx, t], visible[idx, t] = pts, alive
        return tracks, visible
