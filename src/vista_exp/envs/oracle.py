"""What the simulator knows about every pixel, recorded beside each demonstration frame for exact tracks.

Per frame, aligned with the stored (upright) image of the main camera:
    oracle_depth  [H, W] float16   metric depth along the optical axis (m)
    oracle_body   [H, W] int16     MuJoCo body id of the geom seen there, -1 for background
    oracle_xpos   [nbody, 3] float32, oracle_xmat [nbody, 9] float32   body poses in the world frame
    oracle_cam    [13] float32     camera position (3), orientation matrix (9, row-major), vertical fov (deg)
    oracle_flip   [2] int8         (rows, cols) flipped between MuJoCo's renderer and the stored image
`vista_exp.tracking.sim_oracle` turns these into tracks: a query pixel is lifted to 3D with its depth,
attached to its body, moved with the body's recorded pose and projected back, with occlusion from depth.
"""

from __future__ import annotations

import numpy as np

KEYS = ("oracle_depth", "oracle_body", "oracle_xpos", "oracle_xmat", "oracle_cam", "oracle_flip")
FLIPS = ((0, 0), (1, 0), (0, 1), (1, 1))


def apply_flip(image: np.ndarray, flip) -> np.ndarray:
    """Flip rows and/or columns of an [H, W, ...] array."""
    out = image[::-1] if flip[0] else image
    out = out[:, ::-1] if flip[1] else out
    return np.ascontiguousarray(out)


class OracleRecorder:
    """Renders depth and segmentation of the env's main camera with its own mujoco.Renderer.

    The orientation relating MuJoCo's renderer to the env's upright image is found at every reset by
    comparing the two RGB renders (it is one of four flips), so no simulator's convention is assumed.
    """

    def __init__(self, env):
        self.env = env
        self._renderer = None
        self._model = None
        self.flip = (0, 0)

    def _ensure_renderer(self, model, size: tuple[int, int]):
        import mujoco

        if self._model is not model:  # LIBERO rebuilds its model on random resets
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(model, height=size[0], width=size[1])
            self._model = model
        return self._renderer

    def _render(self, data, camera: str, depth: bool = False, segmentation: bool = False) -> np.ndarray:
        r = self._renderer
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        if depth:
            r.enable_depth_rendering()
        if segmentation:
            r.enable_segmentation_rendering()
        r.update_scene(data, camera=camera)
        out = r.render().copy()
        self.env.make_render_current()
        return out

    def reset(self, obs: dict) -> None:
        """Call right after env.reset: (re)creates the renderer and finds the flip against obs['image']."""
        model, data, camera = self.env.mujoco_handles()
        image = obs["image"]
        self._ensure_renderer(model, image.shape[:2])
        rgb = self._render(data, camera).astype(np.int16)
        errors = [np.abs(apply_flip(rgb, f) - image).mean() for f in FLIPS]
        self.flip = FLIPS[int(np.argmin(errors))]

    def record(self) -> dict[str, np.ndarray]:
        """The oracle arrays of the current simulator state (call with every stored frame)."""
        import mujoco

        model, data, camera = self.env.mujoco_handles()
        depth = self._render(data, camera, depth=True)
        seg = self._render(data, camera, segmentation=True)
        geom = seg[..., 0]
        is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom >= 0)
        body = np.where(is_geom, model.geom_bodyid[np.clip(geom, 0, model.ngeom - 1)], -1).astype(np.int16)
        cam = model.camera(camera).id
        return {
            "oracle_depth": apply_flip(depth, self.flip).astype(np.float16),
            "oracle_body": apply_flip(body, self.flip),
            "oracle_xpos": data.xpos.astype(np.float32).copy(),
            "oracle_xmat": data.xmat.astype(np.float32).copy(),
            "oracle_cam": np.concatenate([data.cam_xpos[cam], data.cam_xmat[cam], [model.cam_fovy[cam]]]).astype(np.float32),
            "oracle_flip": np.asarray(self.flip, np.int8),
        }

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
