"""LeRobot datasets (v2.x): meta/info.json, meta/episodes.jsonl, meta/tasks.jsonl,
data/chunk-XXX/episode_YYYYYY.parquet (action, observation.state, task_index, ...) and
videos/chunk-XXX/<video key>/episode_YYYYYY.mp4, or images stored in the parquet rows.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from vista_exp.data.store import Episode
from vista_exp.errors import VistaError
from vista_exp.fileio import read_json


def _jsonl(path: Path) -> list[dict]:
    if not path.exists():
        raise VistaError(
            f"the LeRobot dataset lacks '{path}'",
            "pass a complete LeRobot v2.x dataset (meta/ holds info.json, tasks.jsonl, episodes.jsonl)",
        )
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as err:
                raise VistaError(
                    f"line {number} of '{path}' is not JSON ({err})", "the dataset's metadata is damaged: download or export it again"
                ) from None
    return rows


def read_video(path: Path) -> np.ndarray:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame[:, :, ::-1])
    cap.release()
    if not frames:
        raise VistaError(
            f"could not decode '{path}'",
            "OpenCV's ffmpeg may lack the codec (LeRobot often uses AV1): re-encode with "
            "`ffmpeg -i in.mp4 -c:v libx264 out.mp4` or install an OpenCV build with AV1",
        )
    return np.stack(frames)


def read_parquet(pq, path: Path) -> dict:
    """One episode's parquet file as columns; a missing or malformed one is a VistaError naming it."""
    import pyarrow as pa

    try:
        return pq.read_table(path).to_pydict()
    except (pa.ArrowException, OSError) as err:
        raise VistaError(
            f"'{path}' is not a readable parquet file ({type(err).__name__}: {err})",
            "the dataset is incomplete or damaged: download or export it again",
        ) from None


def inside(root: Path, relative: str, key: str) -> Path:
    """root / relative, refused unless it stays inside the dataset: info.json's paths are templates the dataset
    supplies, and one with `..` or an absolute path would read (and import) files from elsewhere."""
    path = (root / relative).resolve()
    if not path.is_relative_to(root.resolve()):
        raise VistaError(
            f"meta/info.json's {key} {relative!r} points outside the dataset at '{root}'",
            f"a LeRobot {key} is relative to the dataset root, e.g. data/chunk-{{episode_chunk:03d}}/episode_{{episode_index:06d}}.parquet; "
            "fix info.json or re-download the dataset",
        )
    return path


def read_lerobot(src: str | Path, image_key: str | None = None, action_key: str = "action") -> Iterator[Episode]:
    try:
        import pyarrow.parquet as pq
    except ImportError as err:
        raise VistaError(
            "reading LeRobot parquet files needs pyarrow", "install the import extra: .venv/bin/pip install -e '.[import]'"
        ) from err
    root = Path(src)
    if not (root / "meta" / "info.json").exists():
        raise VistaError(f"no LeRobot dataset at '{root}' (missing meta/info.json)", "pass the dataset's root folder")
    info = read_json(root / "meta" / "info.json")
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict) or "data_path" not in info:
        raise VistaError(
            f"'{root / 'meta' / 'info.json'}' lacks LeRobot's features and data_path",
            "the dataset's metadata is damaged or of another format: download or export it again (LeRobot v2.x)",
        )
    features = info["features"]
    visual = [k for k, v in features.items() if v.get("dtype") in ("video", "image")]
    if not visual:
        raise VistaError(f"the LeRobot dataset at '{root}' has no image or video feature", "pick a dataset with camera images")
    image_key = image_key or visual[0]
    if image_key not in features:
        raise VistaError(f"the LeRobot dataset has no feature {image_key!r}", f"use one of {visual}")
    tasks = {t["task_index"]: t["task"] for t in _jsonl(root / "meta" / "tasks.jsonl")}
    chunk = int(info.get("chunks_size", 1000))
    for ep in _jsonl(root / "meta" / "episodes.jsonl"):
        idx = int(ep["episode_index"])
        fmt = {"episode_chunk": idx // chunk, "episode_index": idx}
        table = read_parquet(pq, inside(root, info["data_path"].format(**fmt), "data_path"))
        actions = np.asarray(table[action_key], np.float32)
        if features[image_key]["dtype"] == "video":
            frames = read_video(inside(root, info["video_path"].format(video_key=image_key, **fmt), "video_path"))
        else:
            frames = np.stack([cv2.imdecode(np.frombuffer(x["bytes"], np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1] for x in table[image_key]])
        if len(frames) < len(actions):
            raise VistaError(f"episode {idx} has {len(actions)} actions but {len(frames)} frames", "the video is truncated")
        task_index = table.get("task_index", [0])[0]
        language = tasks.get(task_index, (ep.get("tasks") or [""])[0])
        extra = {"state": np.asarray(table["observation.state"], np.float32)} if "observation.state" in table else {}
        yield Episode(
            images={"image": frames[: len(actions)]},
            actions=actions,
            language=language,
            task=language.replace(" ", "_"),
            success=True,
            source="lerobot",
            seed=-1,
            extra=extra,
        )
