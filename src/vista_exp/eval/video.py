"""Rollout videos (mp4 through OpenCV's bundled ffmpeg), written atomically."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from vista_exp.fileio import atomic_path


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 20, scale: int = 2) -> Path:
    """frames: RGB uint8 [H, W, 3] each; upscaled by `scale` with nearest neighbour so small renders stay legible."""
    path = Path(path)
    h, w = frames[0].shape[:2]
    with atomic_path(path) as tmp:
        out = tmp.with_suffix(".mp4")
        writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w * scale, h * scale))
        for f in frames:
            writer.write(cv2.resize(f[:, :, ::-1], (w * scale, h * scale), interpolation=cv2.INTER_NEAREST))
        writer.release()
        out.replace(tmp)
    return path
