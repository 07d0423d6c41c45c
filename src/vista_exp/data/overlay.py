"""Track overlays in TraceVLA's style: one colour per track from an HSV map, a polyline, an arrowhead at the end."""

from __future__ import annotations

import cv2
import numpy as np


def track_colours(n: int) -> np.ndarray:
    """n RGB colours evenly spaced in hue (full saturation and value): [n, 3] uint8."""
    hsv = np.stack([np.linspace(0, 180, n, endpoint=False), np.full(n, 255), np.full(n, 255)], -1).astype(np.uint8)
    return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]


def draw_tracks(
    image: np.ndarray, tracks: np.ndarray, visible: np.ndarray | None = None, width: int = 2, arrow_tip: float = 0.3
) -> np.ndarray:
    """image [H, W, 3] uint8 with tracks [n, L, 2] (pixel x, y) drawn on a copy; invisible points are skipped."""
    out = np.ascontiguousarray(image.copy())
    if len(tracks) == 0:  # a frame without active tracks (tracks.on_empty=keep) shows the plain image
        return out
    colours = track_colours(len(tracks))
    for i, pts in enumerate(np.asarray(tracks, np.float32)):
        keep = np.ones(len(pts), bool) if visible is None else np.asarray(visible[i], bool)
        p = np.round(pts[keep]).astype(np.int32)
        if len(p) < 2:
            continue
        colour = tuple(int(c) for c in colours[i])
        cv2.polylines(out, [p[:-1].reshape(-1, 1, 2)], False, colour, width, cv2.LINE_AA)
        cv2.arrowedLine(out, tuple(p[-2].tolist()), tuple(p[-1].tolist()), colour, width, cv2.LINE_AA, tipLength=arrow_tip)
    return out
