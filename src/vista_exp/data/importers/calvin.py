"""CALVIN's released dataset (task_ABC_D, task_D_D, ...) into an episode store, streamed and resumable.

The released layout, per split folder (training/, validation/):
    episode_XXXXXXX.npz          one frame each (7 digits): rgb_static [200, 200, 3], rgb_gripper [84, 84, 3],
                                 actions [7] (absolute), rel_actions [7] (relative, scaled to [-1, 1]),
                                 robot_obs [15], scene_obs [24], depth and tactile arrays
    ep_start_end_ids.npy         [K, 2] first and last frame of each recorded play episode
    lang_annotations/auto_lang_ann.npy   a pickled dict: info.indx [(start, end)] (last frame included),
                                 language.ann [str], language.task [str], language.emb

One store episode per language-annotated window, cut to its first `max_frames` frames (the paper's CALVIN
windows: at most 64), with the relative 7-DoF actions as recorded (the gripper entry is CALVIN's: +1 open,
-1 close; the store records it), the static camera (and the gripper camera with `wrist`), robot_obs and
scene_obs per step, the instruction and the task name. Frames are read one file at a time, so memory holds
one window; windows are written `shard_size` to a shard into `.OUT.partial`, and a re-run after a kill keeps
the shards already written and goes on with the next; the finished store is renamed onto OUT.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np

from vista_exp.data.importers.npy_objects import load_object_npy
from vista_exp.data.store import Episode, create_store, finalize_store, update_meta, write_shard
from vista_exp.errors import VistaError
from vista_exp.fileio import read_json

ANNOTATIONS = Path("lang_annotations") / "auto_lang_ann.npy"
SPLITS = ("training", "validation")
GRIPPER_VALUES = {"open": 1.0, "close": -1.0}  # CALVIN's rel_actions[6]


def split_folder(src: str | os.PathLike, split: str) -> Path:
    """The split folder: SRC/<split>, or SRC itself when it is a split folder."""
    if split not in SPLITS:
        raise VistaError(f"unknown CALVIN split {split!r}", f"use --split {' or --split '.join(SPLITS)}")
    src = Path(src)
    folder = src / split if (src / split / ANNOTATIONS).exists() else src
    if not (folder / ANNOTATIONS).exists():
        raise VistaError(
            f"'{src}' holds no CALVIN {split} split (no {split}/{ANNOTATIONS})",
            "pass the extracted dataset folder (e.g. task_ABC_D), which holds training/ and validation/",
        )
    return folder


def read_windows(folder: Path) -> list[tuple[int, int, str, str]]:
    """(first frame, last frame, instruction, task) of every annotated window, in the file's order."""
    path = folder / ANNOTATIONS
    try:
        data = load_object_npy(path).item()  # CALVIN's own format: a pickled dict, read without running code
        indx, ann, task = data["info"]["indx"], data["language"]["ann"], data["language"]["task"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError, pickle.UnpicklingError) as err:
        raise VistaError(
            f"'{path}' is not CALVIN's language annotation file ({type(err).__name__}: {err})",
            "the download is damaged or another file: extract the dataset again",
        ) from None
    if not len(indx) == len(ann) == len(task):
        raise VistaError(
            f"'{path}' has {len(indx)} windows but {len(ann)} instructions and {len(task)} task names",
            "the annotation file is damaged: extract the dataset again",
        )
    return [(int(s), int(e), str(a), str(t)) for (s, e), a, t in zip(indx, ann, task)]


def frame_file(folder: Path, index: int) -> Path:
    return folder / f"episode_{index:07d}.npz"


def read_frame(folder: Path, index: int, needed_by: str) -> dict[str, np.ndarray]:
    """The arrays of one frame file (all of them loaded: an npz member is read on access)."""
    path = frame_file(folder, index)
    try:
        with np.load(path) as f:
            return {k: f[k] for k in ("rgb_static", "rgb_gripper", "rel_actions", "robot_obs", "scene_obs")}
    except FileNotFoundError:
        raise VistaError(f"{needed_by} needs '{path}', which is missing", "the split is incomplete: extract the whole download") from None
    except (OSError, ValueError, KeyError) as err:
        raise VistaError(
            f"'{path}' is not a CALVIN frame ({type(err).__name__}: {err})", "the file is damaged: extract the dataset again"
        ) from None


def read_window(folder: Path, start: int, end: int, language: str, task: str, number: int, max_frames: int, wrist: bool) -> Episode:
    """One window's frames [start, min(end, start + max_frames - 1)] as an Episode."""
    last = min(end, start + max_frames - 1)
    static, gripper, actions, robot, scene = [], [], [], [], []
    for i in range(start, last + 1):
        f = read_frame(folder, i, f"window {number} ('{task}', frames {start}..{end})")
        static.append(f["rgb_static"])
        if wrist:
            gripper.append(f["rgb_gripper"])
        actions.append(f["rel_actions"])
        robot.append(f["robot_obs"])
        scene.append(f["scene_obs"])
    images = {"image": np.stack(static).astype(np.uint8)}
    if wrist:
        images["wrist"] = np.stack(gripper).astype(np.uint8)
    return Episode(
        images=images,
        actions=np.stack(actions).astype(np.float32),
        language=language,
        task=task,
        source="calvin",
        seed=number,
        extra={"robot_obs": np.stack(robot).astype(np.float32), "scene_obs": np.stack(scene).astype(np.float32)},
    )


def import_calvin(
    src: str | os.PathLike,
    out: str | os.PathLike,
    split: str = "training",
    max_frames: int = 64,
    shard_size: int = 32,
    wrist: bool = False,
    progress: bool = True,
) -> Path:
    """Import a CALVIN split into a new store at `out` (resuming an import of the same source that was cut off)."""
    from tqdm import tqdm

    out = Path(out)
    if out.exists():
        raise VistaError(f"'{out}' already exists", "import into a new folder; existing stores are never modified")
    if max_frames < 2 or shard_size < 1:
        raise VistaError(
            f"--max-frames {max_frames} / shard size {shard_size}: too small", "use --max-frames of at least 2 (the paper: 64)"
        )
    folder = split_folder(src, split)
    windows = read_windows(folder)
    if not windows:
        raise VistaError(f"'{folder / ANNOTATIONS}' annotates no windows", "import a split with language annotations")
    source = {"path": str(folder.resolve()), "split": split, "windows": len(windows), "max_frames": int(max_frames), "wrist": bool(wrist)}
    partial = out.parent / f".{out.name}.partial"
    if partial.exists() and not (partial / "meta.json").exists():  # ours always appears with its meta.json
        raise VistaError(
            f"'{partial}' exists but is not a cut-off import of this command (it has no meta.json): it is someone else's folder",
            f"move it away, or import into another folder than '{out}'; '{partial}' is left as it is",
        )
    if (partial / "meta.json").exists() and read_json(partial / "meta.json").get("calvin") != source:
        raise VistaError(
            f"'{partial}' holds a cut-off import of another CALVIN source or settings",
            f"re-run with the same source and options to finish it, or remove '{partial}'",
        )
    cameras = ["image", "wrist"] if wrist else ["image"]
    root = create_store(
        partial,
        action_dim=7,
        cameras=cameras,
        source="calvin",
        calvin=source,
        gripper="env",
        gripper_values=GRIPPER_VALUES,
        fast_render=False,
        verified=False,
    )
    update_meta(root, image_size=int(read_frame(folder, windows[0][0], "the first window")["rgb_static"].shape[0]))
    shards = range(0, len(windows), shard_size)
    with tqdm(total=len(windows), desc=f"CALVIN {split}", unit="window", disable=not progress) as bar:
        for number, at in enumerate(shards):
            name = f"calvin_{number:05d}"
            part = windows[at : at + shard_size]
            if not (root / f"{name}.hdf5").exists():  # a shard appears whole (written atomically): kept on resume
                write_shard(root, name, (read_window(folder, s, e, a, t, at + k, max_frames, wrist) for k, (s, e, a, t) in enumerate(part)))
            bar.update(len(part))
    finalize_store(root)
    os.replace(root, out)
    return out
