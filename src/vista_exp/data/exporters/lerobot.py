"""An episode store as a LeRobot v3.0 dataset (what LeRobot 0.4 reads and writes), in LeRobot's documented layout.

OUT/meta/info.json              codebase_version v3.0, fps, the features, the data path template
OUT/meta/tasks.parquet          the instructions (the index, as pandas writes it) with their task_index
OUT/meta/episodes/chunk-000/file-000.parquet   a row per episode: its length, tasks and rows in the data
OUT/data/chunk-000/file-NNN.parquet            the frames of consecutive episodes (at most ~100 MB a file)

Each frame row holds observation.images.<camera> (a PNG, LeRobot's `image` feature: lossless), action,
observation.state where the store has a state, and LeRobot's timestamp, frame_index, episode_index, index and
task_index. meta/stats.json holds LeRobot's per-feature statistics (min, max, mean, std, count) of the actions
and states.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, write_json

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
CHUNKS_SIZE = 1000  # files per chunk folder (LeRobot's default)
DATA_FILE_MB = 100  # a data file is closed past this size (LeRobot's default data_files_size_in_mb)
# control rates of the simulators the stores come from (Hz): robosuite's LIBERO control_freq, Meta-World's
# 0.0025 s timestep x frame_skip 5, CALVIN's 30 Hz recordings
SUITE_FPS = {"libero": 20, "metaworld": 80, "calvin": 30}
INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")


def store_fps(meta: dict, fps: float | None) -> float:
    if fps is not None:
        if not fps > 0:
            raise VistaError(f"--fps {fps} is not a frame rate", "pass a positive number of frames per second, e.g. --fps 20")
        return float(fps)
    suite = str(meta.get("suite") or "")
    for prefix, rate in SUITE_FPS.items():
        if suite.startswith(prefix):
            return float(rate)
    raise VistaError(
        f"the store's frame rate is unknown (its suite is {suite or 'not recorded'})", "pass it: vista-export lerobot STORE OUT --fps 20"
    )


def feature_stats(values: np.ndarray) -> dict:
    """LeRobot's statistics of one feature over all frames [N, D]."""
    return {
        "min": values.min(0).tolist(),
        "max": values.max(0).tolist(),
        "mean": values.mean(0).tolist(),
        "std": values.std(0).tolist(),
        "count": [int(len(values))],
    }


INDEX = "__index_level_0__"  # where pandas keeps a frame's unnamed index


def pandas_metadata() -> bytes:
    """Arrow's `pandas` schema metadata of tasks.parquet as LeRobot writes it (a frame of task_index whose unnamed
    index is the task string): pandas.read_parquet, which LeRobot reads it with, rebuilds that index from it."""
    return json.dumps(
        {
            "index_columns": [INDEX],
            "column_indexes": [
                {"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}
            ],
            "columns": [
                {"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
                {"name": None, "field_name": INDEX, "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
            ],
            "attributes": {},
            "creator": {"library": "pyarrow", "version": __import__("pyarrow").__version__},
            "pandas_version": "2.2.3",
        }
    ).encode()


def export_lerobot(store_path: str | Path, out: str | Path, fps: float | None = None) -> Path:
    """Write the store at store_path as a new LeRobot v3.0 dataset folder `out` (which must not exist)."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as err:
        raise VistaError(
            "writing LeRobot parquet files needs pyarrow", "install the import extra: .venv/bin/pip install -e '.[import]'"
        ) from err
    from vista_exp.data.store import EpisodeStore

    out = Path(out)
    if out.exists():
        raise VistaError(f"'{out}' already exists", "export into a new folder; an export never touches an existing one")
    store = EpisodeStore(store_path)
    if len(store) == 0:
        raise VistaError(f"the store at '{store_path}' holds no episodes", "export a store with episodes")
    rate = store_fps(store.meta, fps)
    with_state = all("state" in store.extra(e, ("state",)) for e in range(len(store)))
    instructions = sorted({store.attrs(e)["language"] for e in range(len(store))})
    task_index = {t: i for i, t in enumerate(instructions)}
    cameras = {c: f"observation.images.{c}" for c in store.cameras}
    with atomic_path(out, is_dir=True) as tmp:
        (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
        rows: list[dict] = []  # one per episode, for meta/episodes
        columns: dict[str, list] = {}
        file_index, file_bytes, frame_base = 0, 0, 0
        actions_all, states_all, shapes = [], [], {}

        def flush() -> None:
            nonlocal file_index, file_bytes, columns
            if not columns:
                return
            table = pa.table({k: pa.array(v, type=types[k]) for k, v in columns.items()})
            path = tmp / DATA_PATH.format(chunk_index=file_index // CHUNKS_SIZE, file_index=file_index % CHUNKS_SIZE)
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
            file_index, file_bytes, columns = file_index + 1, 0, {}

        types: dict = {}
        for e in range(len(store)):
            actions = store.actions(e).astype(np.float32)
            length = len(actions)
            images = {c: store.frames(e, c) for c in cameras}
            state = store.extra(e, ("state",)).get("state") if with_state else None
            language = store.attrs(e)["language"]
            frame = {
                **{
                    key: [{"bytes": cv2.imencode(".png", x[:, :, ::-1])[1].tobytes(), "path": None} for x in images[c]]
                    for c, key in cameras.items()
                },
                "action": actions.tolist(),
                **({"observation.state": state.astype(np.float32).tolist()} if state is not None else {}),
                "timestamp": [t / rate for t in range(length)],
                "frame_index": list(range(length)),
                "episode_index": [e] * length,
                "index": list(range(frame_base, frame_base + length)),
                "task_index": [task_index[language]] * length,
            }
            if not types:
                image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
                types = {key: image_type for key in cameras.values()}
                types["action"] = pa.list_(pa.float32(), actions.shape[1])
                if state is not None:
                    types["observation.state"] = pa.list_(pa.float32(), state.shape[1])
                types.update({"timestamp": pa.float32(), **{k: pa.int64() for k in INDEX_FEATURES[1:]}})
                shapes = {key: list(images[c].shape[1:]) for c, key in cameras.items()}
                shapes["action"] = [actions.shape[1]]
                if state is not None:
                    shapes["observation.state"] = [state.shape[1]]
            for k, v in frame.items():
                columns.setdefault(k, []).extend(v)
            actions_all.append(actions)
            if state is not None:
                states_all.append(state.astype(np.float32))
            rows.append(
                {
                    "episode_index": e,
                    "tasks": [language],
                    "length": length,
                    "data/chunk_index": file_index // CHUNKS_SIZE,
                    "data/file_index": file_index % CHUNKS_SIZE,
                    "dataset_from_index": frame_base,
                    "dataset_to_index": frame_base + length,
                    "meta/episodes/chunk_index": 0,
                    "meta/episodes/file_index": 0,
                }
            )
            frame_base += length
            file_bytes += sum(len(x["bytes"]) for key in cameras.values() for x in frame[key]) + actions.nbytes
            if file_bytes > DATA_FILE_MB * 2**20:
                flush()
        flush()
        episodes = {k: [r[k] for r in rows] for k in rows[0]}
        episode_types = {k: pa.int64() for k in episodes if k != "tasks"}
        episode_types["tasks"] = pa.list_(pa.string())
        pq.write_table(
            pa.table({k: pa.array(v, type=episode_types[k]) for k, v in episodes.items()}),
            tmp / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
        )
        tasks = pa.table({"task_index": pa.array(list(task_index.values()), pa.int64()), INDEX: pa.array(instructions, pa.large_string())})
        tasks = tasks.replace_schema_metadata({b"pandas": pandas_metadata()})
        pq.write_table(tasks, tmp / "meta" / "tasks.parquet")
        features = {
            **{key: {"dtype": "image", "shape": shapes[key], "names": ["height", "width", "channels"]} for key in cameras.values()},
            "action": {"dtype": "float32", "shape": shapes["action"], "names": None},
            **({"observation.state": {"dtype": "float32", "shape": shapes["observation.state"], "names": None}} if with_state else {}),
            "timestamp": {"dtype": "float32", "shape": [1], "names": None},
            **{k: {"dtype": "int64", "shape": [1], "names": None} for k in INDEX_FEATURES[1:]},
        }
        write_json(
            tmp / "meta" / "info.json",
            {
                "codebase_version": CODEBASE_VERSION,
                "robot_type": None,
                "total_episodes": len(rows),
                "total_frames": frame_base,
                "total_tasks": len(instructions),
                "chunks_size": CHUNKS_SIZE,
                "data_files_size_in_mb": DATA_FILE_MB,
                "video_files_size_in_mb": 500,
                "fps": rate,
                "splits": {"train": f"0:{len(rows)}"},
                "data_path": DATA_PATH,
                "video_path": None,
                "features": features,
            },
        )
        stats = {"action": feature_stats(np.concatenate(actions_all))}
        if with_state:
            stats["observation.state"] = feature_stats(np.concatenate(states_all))
        write_json(tmp / "meta" / "stats.json", stats)
    return out
