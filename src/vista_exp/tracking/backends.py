"""Tracker backends behind one interface, chosen by `tracker=<name>`.

Every backend is a callable
    tracker(frames [T, H, W, 3] uint8, queries [N, 3] (t, x, y), oracle=None) -> (tracks [N, T, 2] (x, y), visible [N, T] bool)
with pixel coordinates in OpenCV's convention. `oracle` carries recorded simulator arrays for
`sim_oracle` and is ignored by the others. CoTracker3 and TAPNext are optional: their packages and
weights are not installable here, so they are imported only when chosen and fail with instructions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from vista_exp.errors import VistaError
from vista_exp.tracking.inputs import check_inputs
from vista_exp.tracking.lk import LKTracker
from vista_exp.tracking.sim_oracle import SimOracleTracker


def _weights(path, name: str, where: str) -> Path:
    if not path or not Path(str(path)).exists():
        raise VistaError(
            f"tracker={name} needs its weights at tracker.weights={path!r}, and no file is there",
            f"download them ({where}) and pass tracker.weights=/path/to/file",
        )
    return Path(str(path))


def _import(module: str, name: str, install: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise VistaError(
            f"tracker={name} needs the '{module.split('.')[0]}' package, which is not installed ({err})",
            f"install it: {install}; or use tracker=lk",
        ) from err


class CoTrackerTracker:
    """CoTracker3 (offline) from a local checkpoint; runs on CUDA when available."""

    def __init__(self, weights: str | None, device: str = "auto"):
        predictor = _import("cotracker.predictor", "cotracker", "pip install git+https://github.com/facebookresearch/co-tracker")
        import torch

        self.device = ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
        ckpt = _weights(weights, "cotracker", "scaled_offline.pth from the facebook/cotracker3 model page")
        self.model = predictor.CoTrackerPredictor(checkpoint=str(ckpt)).to(self.device).eval()

    def __call__(self, frames, queries, oracle=None):
        import torch

        frames, queries = check_inputs(frames, queries)
        video = torch.from_numpy(frames).permute(0, 3, 1, 2)[None].float().to(self.device)  # [1, T, 3, H, W] in 0..255
        with torch.no_grad():
            tracks, vis = self.model(video, queries=torch.from_numpy(queries)[None].to(self.device))  # [1,T,N,2], [1,T,N]
        return tracks[0].permute(1, 0, 2).cpu().numpy(), vis[0].T.cpu().numpy().astype(bool)


class TAPNextTracker:
    """TAPNext / BootsTAPNext (PyTorch port in google-deepmind/tapnet) from a local .npz checkpoint.

    It runs online, one frame at a time, at 256x256 with frames in [-1, 1] and queries as (t, y, x);
    every query must be on the first frame (the annotator's grid is).
    """

    def __init__(self, weights: str | None, device: str = "auto", resolution: int = 256):
        mod = _import("tapnet.tapnext.tapnext_torch", "tapnext", "pip install git+https://github.com/google-deepmind/tapnet")
        utils = _import("tapnet.tapnext.tapnext_torch_utils", "tapnext", "pip install git+https://github.com/google-deepmind/tapnet")
        import torch

        self.device = ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
        ckpt = _weights(weights, "tapnext", "bootstapnext_ckpt.npz from the tapnet checkpoints bucket")
        self.resolution = int(resolution)
        model = mod.TAPNext(image_size=(self.resolution, self.resolution))
        self.model = utils.restore_model_from_jax_checkpoint(model, str(ckpt)).to(self.device).eval()
        self.certainty = utils.tracker_certainty

    def __call__(self, frames, queries, oracle=None):
        import cv2
        import torch

        frames, queries = check_inputs(frames, queries)
        if np.any(queries[:, 0] != 0):
            raise VistaError(
                "tracker=tapnext tracks online from the first frame; got queries on later frames",
                "query every point on frame 0 of the clip",
            )
        T, H, W = frames.shape[:3]
        r = self.resolution
        video = np.stack([cv2.resize(f, (r, r), interpolation=cv2.INTER_AREA) for f in frames]).astype(np.float32) / 127.5 - 1
        sx, sy = r / W, r / H
        q = np.stack([queries[:, 0], queries[:, 2] * sy, queries[:, 1] * sx], -1)
        out_tracks, out_vis = [], []
        with torch.no_grad():
            v = torch.from_numpy(video)[None].to(self.device)
            state = None
            for t in range(T):
                kwargs = {"query_points": torch.from_numpy(q)[None].to(self.device)} if state is None else {"state": state}
                tracks, track_logits, visible_logits, state = self.model(video=v[:, t : t + 1], **kwargs)
                vis = (visible_logits > 0).squeeze(-1)
                out_tracks.append(tracks[0, 0].cpu().numpy())  # [N, 2] as (y, x)
                out_vis.append(vis[0, 0].cpu().numpy())
        tracks = np.stack(out_tracks, 1)[..., ::-1] / np.array([sx, sy])
        return tracks.astype(np.float32), np.stack(out_vis, 1).astype(bool)


def make_tracker(cfg: DictConfig):
    """The backend named by tracker.name, configured from the tracker group (`needs_oracle` says whether it reads simulator state)."""
    name = str(cfg.name)
    if name == "lk":
        backend = LKTracker(win_size=int(cfg.win_size), max_level=int(cfg.max_level), fb_threshold=float(cfg.fb_threshold))
    elif name == "sim_oracle":
        backend = SimOracleTracker(occlusion_tol=float(cfg.occlusion_tol), occlusion_rel=float(cfg.occlusion_rel))
    elif name == "cotracker":
        backend = CoTrackerTracker(cfg.weights, str(cfg.device))
    elif name == "tapnext":
        backend = TAPNextTracker(cfg.weights, str(cfg.device), int(cfg.resolution))
    else:
        raise VistaError(f"unknown tracker {name!r}", "use tracker=lk, sim_oracle, cotracker or tapnext")
    return backend
