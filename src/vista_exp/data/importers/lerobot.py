"""LeRobot datasets, by meta/info.json's codebase_version.

v2.0 / v2.1: meta/episodes.jsonl, meta/tasks.jsonl, one parquet file per episode
(data/chunk-XXX/episode_YYYYYY.parquet: action, observation.state, task_index, ...) and one video per episode
and camera (videos/chunk-XXX/<video key>/episode_YYYYYY.mp4), or images stored in the parquet rows.

v3.0 (LeRobot 0.4): many episodes per file. meta/tasks.parquet (the task strings, its index, with their
task_index), meta/episodes/chunk-XXX/file-YYY.parquet (a row per episode: its length, tasks, the data file it
sits in, and per camera the video file and the episode's from/to timestamps in it),
data/chunk-XXX/file-YYY.parquet (the frames of consecutive episodes, with episode_index and timestamp) and
videos/<video key>/chunk-XXX/file-YYY.mp4 (consecutive episodes' frames, one video per file).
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


def read_parquet(pq, path: Path, as_table: bool = False):
    """A parquet file as columns (or the pyarrow Table); a missing or malformed one is a VistaError naming it."""
    import pyarrow as pa

    try:
        table = pq.read_table(path)
        return table if as_table else table.to_pydict()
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
            "the dataset's metadata is damaged or of another format: download or export it again (LeRobot v2.x or v3.0)",
        )
    version = str(info.get("codebase_version", "v2.1"))
    readers = {"v2.0": _episodes_v2, "v2.1": _episodes_v2, "v3.0": _episodes_v3}
    if version not in readers:
        raise VistaError(
            f"the LeRobot dataset at '{root}' is codebase_version {version!r}, which this importer does not read",
            f"convert it with LeRobot's own converter to one of {', '.join(readers)} (e.g. lerobot's convert_dataset_v21_to_v30)",
        )
    features = info["features"]
    visual = [k for k, v in features.items() if v.get("dtype") in ("video", "image")]
    if not visual:
        raise VistaError(f"the LeRobot dataset at '{root}' has no image or video feature", "pick a dataset with camera images")
    image_key = image_key or visual[0]
    if image_key not in features:
        raise VistaError(f"the LeRobot dataset has no feature {image_key!r}", f"use one of {visual}")
    for idx, table, frames, language in readers[version](pq, root, info, image_key):
        actions = np.asarray(table[action_key], np.float32)
        if len(frames) < len(actions):
            raise VistaError(f"episode {idx} has {len(actions)} actions but {len(frames)} frames", "the video is truncated")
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


def decode_images(column: list) -> np.ndarray:
    """An image feature's parquet column ({bytes, path} per row, PNG or JPEG) as frames [T, H, W, 3] uint8 RGB."""
    return np.stack([cv2.imdecode(np.frombuffer(x["bytes"], np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1] for x in column])


def _episodes_v2(pq, root: Path, info: dict, image_key: str):
    """(episode index, its columns, its frames [T, H, W, 3], its instruction) per episode, v2.x layout."""
    tasks = {t["task_index"]: t["task"] for t in _jsonl(root / "meta" / "tasks.jsonl")}
    chunk = int(info.get("chunks_size", 1000))
    for ep in _jsonl(root / "meta" / "episodes.jsonl"):
        idx = int(ep["episode_index"])
        fmt = {"episode_chunk": idx // chunk, "episode_index": idx}
        table = read_parquet(pq, inside(root, info["data_path"].format(**fmt), "data_path"))
        if info["features"][image_key]["dtype"] == "video":
            frames = read_video(inside(root, info["video_path"].format(video_key=image_key, **fmt), "video_path"))
        else:
            frames = decode_images(table[image_key])
        task_index = table.get("task_index", [0])[0]
        yield idx, table, frames, tasks.get(task_index, (ep.get("tasks") or [""])[0])


def _meta_parquet(pq, path: Path, what: str) -> dict:
    if not path.exists():
        raise VistaError(f"the LeRobot v3.0 dataset lacks '{path}' ({what})", "pass a complete LeRobot v3.0 dataset (download it again)")
    return read_parquet(pq, path)


def _episodes_v3(pq, root: Path, info: dict, image_key: str):
    """(episode index, its columns, its frames [T, H, W, 3], its instruction) per episode, v3.0 layout: each
    data file is read once for all of its episodes, each video file decoded once."""
    tasks_table = _meta_parquet(pq, root / "meta" / "tasks.parquet", "the task strings")
    task_names = tasks_table.get("task", tasks_table.get("__index_level_0__"))  # pandas' unnamed index, as LeRobot writes it
    if task_names is None or "task_index" not in tasks_table:
        raise VistaError(f"'{root / 'meta' / 'tasks.parquet'}' lacks the task strings and task_index", "download the dataset again")
    tasks = dict(zip(tasks_table["task_index"], task_names))
    episode_files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not episode_files:
        raise VistaError(
            f"the LeRobot v3.0 dataset lacks meta/episodes/chunk-*/file-*.parquet under '{root}'", "download the dataset again"
        )
    episodes = {}
    for path in episode_files:
        table = read_parquet(pq, path)
        for row in range(len(table["episode_index"])):
            episodes[int(table["episode_index"][row])] = {k: v[row] for k, v in table.items() if not k.startswith("stats/")}
    as_video = info["features"][image_key]["dtype"] == "video"
    fps = float(info["fps"])
    import pyarrow.compute as pc

    data_cache: dict = {}
    videos: dict[Path, VideoCursor] = {}
    for idx in sorted(episodes):
        ep = episodes[idx]
        data_file = inside(
            root, info["data_path"].format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"]), "data_path"
        )
        if data_file not in data_cache:
            data_cache = {data_file: read_parquet(pq, data_file, as_table=True)}  # episodes come in file order
        frames_table = data_cache[data_file]
        table = frames_table.filter(pc.equal(frames_table["episode_index"], idx)).to_pydict()
        if as_video:
            key = f"videos/{image_key}"
            video_file = inside(
                root,
                info["video_path"].format(video_key=image_key, chunk_index=ep[f"{key}/chunk_index"], file_index=ep[f"{key}/file_index"]),
                "video_path",
            )
            if video_file not in videos:
                for cursor in videos.values():
                    cursor.close()
                videos = {video_file: VideoCursor(video_file)}
            # a frame's place in the file: the episode's start in it plus the frame's own timestamp
            frames = videos[video_file].frames([round((float(ep[f"{key}/from_timestamp"]) + float(t)) * fps) for t in table["timestamp"]])
        else:
            frames = decode_images(table[image_key])
        task_index = table.get("task_index", [None])[0]
        language = tasks.get(task_index, (list(ep.get("tasks") or []) or [""])[0])
        yield idx, table, frames, str(language)
    for cursor in videos.values():
        cursor.close()


class VideoCursor:
    """Frames of one video file that holds many episodes, read forward: each episode's frames are decoded once,
    and only one episode's are held (a v3.0 video file holds up to 500 MB of episodes)."""

    def __init__(self, path: Path):
        self.path = path
        self._open()

    def _open(self) -> None:
        self.capture = cv2.VideoCapture(str(self.path))
        self.position = 0  # the index of the next frame read

    def frames(self, at: list[int]) -> np.ndarray:
        """Frames number `at` (ascending) [len(at), H, W, 3] uint8 RGB."""
        if at and at[0] < self.position:
            self.close()
            self._open()
        wanted, out = set(at), {}
        while self.position <= (at[-1] if at else -1):
            ok, frame = self.capture.read()
            if not ok:
                raise VistaError(
                    f"'{self.path}' ends at frame {self.position}, before frame {at[-1]} that an episode needs",
                    "the video is truncated, or OpenCV's ffmpeg lacks its codec (LeRobot often uses AV1): download it "
                    "again, or re-encode it with `ffmpeg -i in.mp4 -c:v libx264 out.mp4`",
                )
            if self.position in wanted:
                out[self.position] = frame[:, :, ::-1]
            self.position += 1
        return np.stack([out[k] for k in at])

    def close(self) -> None:
        self.capture.release()
