"""LIBERO's original HDF5 demonstrations (one <task>_demo.hdf5 per task).

Layout: data.attrs["problem_info"] (JSON with "language_instruction"), data/demo_i/actions [T,7],
data/demo_i/obs/agentview_rgb and eye_in_hand_rgb [T,128,128,3] upside down (raw simulator frames),
plus ee/joint/gripper states. Images are rotated upright, as OpenVLA's LIBERO data are.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator

import h5py
import numpy as np

from vista_exp.data.store import Episode
from vista_exp.envs.base import upright
from vista_exp.errors import VistaError

CAMERAS = {"agentview_rgb": "image", "eye_in_hand_rgb": "wrist"}
STATES = ("ee_states", "gripper_states", "joint_states")


def libero_files(src: str | Path) -> list[Path]:
    src = Path(src)
    files = sorted(src.glob("*.hdf5")) if src.is_dir() else [src]
    if not files or not all(f.exists() for f in files):
        raise VistaError(f"no LIBERO HDF5 files at '{src}'", "pass a LIBERO suite folder (e.g. libero_spatial/) or one *_demo.hdf5 file")
    return files


def read_libero_hdf5(src: str | Path, wrist: bool = True) -> Iterator[Episode]:
    for path in libero_files(src):
        task = path.stem.removesuffix("_demo")
        with h5py.File(path, "r") as f:
            if "data" not in f:
                raise VistaError(f"'{path}' has no data group", "this is not a LIBERO/robomimic demonstration file")
            info = json.loads(f["data"].attrs.get("problem_info", "{}"))
            language = info.get("language_instruction") or task.replace("_", " ")
            for key in sorted(f["data"].keys(), key=lambda k: int(k.split("_")[-1])):
                demo = f["data"][key]
                images = {"image": np.stack([upright(x) for x in demo["obs"]["agentview_rgb"][()]])}
                if wrist and "eye_in_hand_rgb" in demo["obs"]:
                    images["wrist"] = np.stack([upright(x) for x in demo["obs"]["eye_in_hand_rgb"][()]])
                extra = {s: demo["obs"][s][()] for s in STATES if s in demo["obs"]}
                yield Episode(images=images, actions=demo["actions"][()].astype(np.float32), language=language,
                              task=task, success=True, source="libero_hdf5", seed=-1, extra=extra)
