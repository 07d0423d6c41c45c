"""Rollout videos in H.264 (yuv420p, through imageio-ffmpeg's bundled ffmpeg): the codec browsers, W&B and
GitHub play. Written atomically."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from vista_exp.fileio import atomic_path


def write_video(path: str | Path, frames: list[np.ndarray], fps: int = 20, scale: int = 2) -> Path:
    """frames: RGB uint8 [H, W, 3] each; upscaled by `scale` with nearest neighbour so small renders stay legible
    (and the sides even, as yuv420p needs)."""
    import imageio_ffmpeg

    path = Path(path)
    h, w = frames[0].shape[:2]
    size = (w * scale + (w * scale) % 2, h * scale + (h * scale) % 2)
    with atomic_path(path) as tmp:
        out = tmp.with_suffix(".mp4")
        writer = imageio_ffmpeg.write_frames(
            str(out),
            size,
            fps=fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            macro_block_size=2,
            ffmpeg_log_level="error",
        )
        writer.send(None)  # start ffmpeg
        try:
            for f in frames:
                writer.send(np.ascontiguousarray(cv2.resize(f, size, interpolation=cv2.INTER_NEAREST)))
        finally:
            writer.close()
        out.replace(tmp)
    return path


def records_video(job, first: bool) -> bool:
    """Whether an episode's frames are kept: the first of its (task, variant) always, every one with
    eval.video_failures (a failure is known only at the end)."""
    return bool(job.video_dir) and (first or bool(getattr(job, "video_failures", False)))


def write_episode_videos(job, seed: int, first: bool, success: bool, frames) -> None:
    """<task>[_blind].mp4 for the first episode; <task>[_blind]_failed_<seed>.mp4 for each failure on request."""
    if frames is None:
        return
    stem = f"{job.task}{'_blind' if job.blind else ''}"
    if first:
        write_video(Path(job.video_dir) / f"{stem}.mp4", frames)
    if not success and getattr(job, "video_failures", False):
        write_video(Path(job.video_dir) / "failures" / f"{stem}_failed_{seed}.mp4", frames)
