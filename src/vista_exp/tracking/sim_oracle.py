"""Exact tracks from recorded simulator state (`tracker=sim_oracle`): the ground truth for other trackers.

A query pixel (t, x, y) is lifted to 3D with the recorded depth at frame t, attached rigidly to the body
seen there, moved with that body's recorded pose to every frame and projected into the camera. It is
visible where it lands inside the image and no nearer surface covers it (recorded depth + tolerance).
Background pixels (no geom) are never visible. Arrays come from `vista_exp.envs.oracle.OracleRecorder`.

MuJoCo cameras look along -z with x right and y up; pixel (x, y) is OpenCV's convention (pixel centres
at integers, y down), the same as the LK tracker's.
"""

from __future__ import annotations

import numpy as np

from vista_exp.envs.oracle import KEYS
from vista_exp.errors import VistaError
from vista_exp.tracking.inputs import check_inputs


def _camera(cam: np.ndarray, height: int) -> tuple[np.ndarray, np.ndarray, float]:
    """cam [13] -> position [3], camera-to-world rotation [3, 3], focal length in pixels."""
    return cam[:3].astype(np.float64), cam[3:12].reshape(3, 3).astype(np.float64), 0.5 * height / np.tan(np.deg2rad(cam[12]) / 2)


def _to_renderer(x: np.ndarray, y: np.ndarray, flip, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Stored-image pixel coordinates <-> MuJoCo renderer coordinates (the map is its own inverse)."""
    return (width - 1 - x if flip[1] else x), (height - 1 - y if flip[0] else y)


def project(points: np.ndarray, cam: np.ndarray, flip, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """World points [..., 3] -> stored-image pixels [..., 2] (x, y) and depth along the optical axis [...]."""
    pos, rot, f = _camera(cam, height)
    pc = (points - pos) @ rot  # camera frame: R^T (p - pos)
    depth = -pc[..., 2]
    safe = np.where(depth > 1e-6, depth, np.nan)
    u = f * pc[..., 0] / safe + (width - 1) / 2
    v = -f * pc[..., 1] / safe + (height - 1) / 2
    u, v = _to_renderer(u, v, flip, height, width)
    return np.stack([u, v], -1), depth


def unproject(xy: np.ndarray, depth: np.ndarray, cam: np.ndarray, flip, height: int, width: int) -> np.ndarray:
    """Stored-image pixels [K, 2] with depths [K] -> world points [K, 3]."""
    pos, rot, f = _camera(cam, height)
    u, v = _to_renderer(xy[:, 0].astype(np.float64), xy[:, 1].astype(np.float64), flip, height, width)
    pc = np.stack([(u - (width - 1) / 2) * depth / f, -(v - (height - 1) / 2) * depth / f, -depth], -1)
    return pc @ rot.T + pos


def require_oracle(oracle: dict[str, np.ndarray] | None, where: str = "this store") -> None:
    """Refuse, with the command that records it, an episode without the oracle arrays."""
    if oracle is None or any(k not in oracle for k in KEYS):
        raise VistaError(
            f"tracker=sim_oracle needs simulator state recorded with the demonstrations, and {where} has none",
            "regenerate the demonstrations with `vista-demos demos.oracle=true` (or annotate with tracker=lk)",
        )


class SimOracleTracker:
    """Same interface as the other trackers, plus the episode's recorded oracle arrays (sliced like frames)."""

    needs_oracle = True

    def __init__(self, occlusion_tol: float = 0.01, occlusion_rel: float = 0.01):
        self.occlusion_tol, self.occlusion_rel = float(occlusion_tol), float(occlusion_rel)

    def __call__(self, frames: np.ndarray, queries: np.ndarray, oracle: dict[str, np.ndarray] | None = None):
        """frames [T, H, W, 3] uint8, queries [N, 3] (t, x, y) -> tracks [N, T, 2], visibility [N, T]."""
        require_oracle(oracle)
        frames, queries = check_inputs(frames, queries)
        T, H, W = frames.shape[:3]
        depth_maps = oracle["oracle_depth"].astype(np.float32)
        if depth_maps.shape[:3] != (T, H, W):
            raise VistaError(
                f"the recorded oracle depth is {list(depth_maps.shape)} but the frames are {list(frames.shape[:3])}",
                "record the oracle at the store's render size (regenerate the demonstrations)",
            )
        flip = tuple(int(v) for v in oracle["oracle_flip"][0])
        q = np.asarray(queries, np.float64).reshape(-1, 3)
        n = len(q)
        tracks, visible = np.zeros((n, T, 2), np.float32), np.zeros((n, T), bool)
        for t0 in np.unique(q[:, 0].astype(int)):
            idx = np.flatnonzero(q[:, 0].astype(int) == t0)
            xy = q[idx, 1:]
            r = np.clip(np.round(xy[:, 1]).astype(int), 0, H - 1)
            c = np.clip(np.round(xy[:, 0]).astype(int), 0, W - 1)
            body = oracle["oracle_body"][t0][r, c].astype(int)
            d0 = depth_maps[t0][r, c].astype(np.float64)
            world = unproject(xy, d0, oracle["oracle_cam"][t0], flip, H, W)
            b = np.maximum(body, 0)
            xpos, xmat = oracle["oracle_xpos"].astype(np.float64), oracle["oracle_xmat"].astype(np.float64).reshape(T, -1, 3, 3)
            local = np.einsum("kji,kj->ki", xmat[t0, b], world - xpos[t0, b])  # R_b^T (p - x_b)
            moved = np.einsum("tkij,kj->tki", xmat[:, b], local) + xpos[:, b]  # [T, K, 3]
            for t in range(T):
                pix, depth = project(moved[t], oracle["oracle_cam"][t], flip, H, W)
                inside = np.isfinite(pix).all(-1) & (pix[:, 0] > -0.5) & (pix[:, 0] < W - 0.5) & (pix[:, 1] > -0.5) & (pix[:, 1] < H - 0.5)
                rr = np.clip(np.round(np.nan_to_num(pix[:, 1])).astype(int), 0, H - 1)
                cc = np.clip(np.round(np.nan_to_num(pix[:, 0])).astype(int), 0, W - 1)
                seen = depth <= depth_maps[t][rr, cc] + self.occlusion_tol + self.occlusion_rel * depth
                tracks[idx, t] = np.nan_to_num(pix)
                visible[idx, t] = inside & seen & (body >= 0)
            tracks[idx, t0], visible[idx, t0] = xy, body >= 0
        return tracks, visible
