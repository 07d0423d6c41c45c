"""OpenVLA's modified LIBERO RLDS datasets (libero_*_no_noops): TFRecords of whole episodes.

Each record is one episode with per-step features flattened over steps:
steps/observation/image and wrist_image (encoded JPEG/PNG bytes, 256x256, already upright),
steps/observation/state [T*8], steps/action [T*7], steps/language_instruction (bytes per step),
episode_metadata/file_path.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vista_exp.data.importers.tfrecord import parse_example, read_records
from vista_exp.data.store import Episode
from vista_exp.errors import VistaError


def rlds_files(src: str | Path) -> list[Path]:
    src = Path(src)
    files = sorted(p for p in (src.rglob("*.tfrecord*") if src.is_dir() else [src]) if p.is_file())
    if not files:
        raise VistaError(f"no TFRecord files at '{src}'", "pass the dataset folder, e.g. .../libero_spatial_no_noops/1.0.0")
    return files


def decode_image(buf: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(buf, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise VistaError("an image in the RLDS record could not be decoded", "the TFRecord is corrupt; download it again")
    return img[:, :, ::-1].copy()


def read_rlds(src: str | Path, action_dim: int = 7, wrist: bool = True) -> Iterator[Episode]:
    for path in rlds_files(src):
        for record in read_records(path):
            ex = parse_example(record)
            if "steps/action" not in ex or "steps/observation/image" not in ex:
                raise VistaError(
                    f"a record in '{path}' has no steps/action or steps/observation/image",
                    "this importer reads OpenVLA's LIBERO RLDS (libero_*_no_noops)",
                )
            frames = ex["steps/observation/image"]
            actions = np.asarray(ex["steps/action"], np.float32).reshape(len(frames), action_dim)
            images = {"image": np.stack([decode_image(b) for b in frames])}
            if wrist and ex.get("steps/observation/wrist_image"):
                images["wrist"] = np.stack([decode_image(b) for b in ex["steps/observation/wrist_image"]])
            extra = {}
            if "steps/observation/state" in ex and len(ex["steps/observation/state"]):
                extra["state"] = np.asarray(ex["steps/observation/state"], np.float32).reshape(len(frames), -1)
            language = ex["steps/language_instruction"][0].decode() if ex.get("steps/language_instruction") else ""
            file_path = ex.get("episode_metadata/file_path", [b""])
            task = Path(file_path[0].decode()).stem.removesuffix("_demo") if file_path and file_path[0] else language.replace(" ", "_")
            yield Episode(images=images, actions=actions, language=language, task=task, success=True, source="rlds", seed=-1, extra=extra)
