"""LIBERO's original HDF5 demonstrations (one <task>_demo.hdf5 per task).

Layout: data.attrs["problem_info"] (JSON with "language_instruction"), data/demo_i/actions [T,7],
data/demo_i/states [T,D] (flattened MuJoCo states), data/demo_i/obs/agentview_rgb and eye_in_hand_rgb
[T,128,128,3] upside down (raw simulator frames), plus ee/joint/gripper states. Images are rotated
upright, as OpenVLA's LIBERO data are.

`replay`: OpenVLA's regeneration of LIBERO ("*_no_noops"): each demonstration is replayed in the simulator
from its first state (after 10 settling steps), re-rendered at 256 px with LIBERO's own render settings,
no-op actions are dropped (compared with the last kept action), and only demonstrations whose replay
succeeds are kept. Without it the frames are the files' own and success is the files' claim.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from vista_exp.data.store import Episode
from vista_exp.envs.base import upright
from vista_exp.envs.rollout import is_noop
from vista_exp.errors import VistaError

CAMERAS = {"agentview_rgb": "image", "eye_in_hand_rgb": "wrist"}
STATES = ("ee_states", "gripper_states", "joint_states")
WAIT_STEPS = 10  # OpenVLA's settling steps before the replay
WAIT_ACTION = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0)


@dataclass(frozen=True)
class Replay:
    """How demonstrations are replayed: render size, the suite (None = found from the task name)."""

    image_size: int = 256
    suite: str | None = None


@dataclass
class ReplayReport:
    """Per task: demonstrations kept (replay succeeded) and dropped, and no-op steps dropped."""

    tasks: dict[str, dict[str, int]] = field(default_factory=dict)

    def count(self, task: str, kept: bool, noops: int) -> None:
        row = self.tasks.setdefault(task, {"kept": 0, "dropped": 0, "noops_dropped": 0})
        row["kept" if kept else "dropped"] += 1
        row["noops_dropped"] += noops

    def table(self) -> str:
        lines = ["| task | kept | dropped (replay failed) | no-op steps dropped |", "|---|---:|---:|---:|"]
        lines += [f"| {t} | {r['kept']} | {r['dropped']} | {r['noops_dropped']} |" for t, r in sorted(self.tasks.items())]
        return "\n".join(lines)


def libero_files(src: str | Path) -> list[Path]:
    src = Path(src)
    files = sorted(src.glob("*.hdf5")) if src.is_dir() else [src]
    if not files or not all(f.exists() for f in files):
        raise VistaError(f"no LIBERO HDF5 files at '{src}'", "pass a LIBERO suite folder (e.g. libero_spatial/) or one *_demo.hdf5 file")
    return files


def open_libero_file(path: Path) -> h5py.File:
    """The file, open, once its layout is LIBERO's: data/demo_<i> groups, each with actions [T, 7] and
    obs/agentview_rgb. Anything else (one of our own store shards, a robomimic file of another robot, random
    bytes) is a VistaError naming the file and what is missing."""
    fix = "pass LIBERO's released *_demo.hdf5 files (libero_spatial/ etc.); an episode store of ours is used as is, not imported"
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise VistaError(f"'{path}' is not a readable HDF5 file ({err})", fix) from None
    try:
        if "data" not in f:
            raise VistaError(f"'{path}' has no data group: it is not a LIBERO demonstration file", fix)
        for key in f["data"].keys():
            demo = f["data"][key]
            if not (key.startswith("demo_") and key[5:].isdigit()) or not isinstance(demo, h5py.Group):
                raise VistaError(f"'{path}' holds data/{key}, not LIBERO's data/demo_<i> groups", fix)
            if "actions" not in demo or demo["actions"].ndim != 2 or demo["actions"].shape[1] != 7:
                raise VistaError(f"data/{key} of '{path}' has no actions [T, 7] (LIBERO's 7-DoF actions)", fix)
            if "obs" not in demo or "agentview_rgb" not in demo["obs"]:
                raise VistaError(f"data/{key} of '{path}' has no obs/agentview_rgb images (LIBERO's layout)", fix)
    except BaseException:
        f.close()
        raise
    return f


def find_suite(task: str, path: Path) -> str:
    """The LIBERO suite that has a task named `task` (LIBERO names each file after its task)."""
    from vista_exp.envs.libero_env import LiberoEnv

    for suite in LiberoEnv.suites:
        if task in LiberoEnv.task_names(suite):
            return suite
    raise VistaError(
        f"'{path.name}' names task {task!r}, which no LIBERO suite has",
        "pass the suite with --suite, or keep LIBERO's file names (<task>_demo.hdf5)",
    )


def replay_demo(env, states: np.ndarray, actions: np.ndarray, wrist: bool) -> tuple[dict, np.ndarray, dict, bool, int]:
    """Replay one demonstration in `env` (a LiberoEnv): (images per camera [T',H,W,3], kept actions [T',7],
    per-step states, success at the end, no-op steps dropped). Frames are the observations each kept action
    was taken from."""
    obs = env.reset(init_state=states[0])
    for _ in range(WAIT_STEPS):
        obs, _, _, _ = env.step(np.asarray(WAIT_ACTION))
    images: dict[str, list] = {"image": []} | ({"wrist": []} if wrist else {})
    kept, extra, last, success, noops = [], {s: [] for s in STATES}, None, False, 0
    for action in actions:
        if is_noop(action, last):
            noops += 1
            continue
        last = action
        images["image"].append(obs["image"])
        if wrist:
            images["wrist"].append(obs["image_wrist"])
        raw = env.raw_obs
        extra["gripper_states"].append(raw["robot0_gripper_qpos"])
        extra["joint_states"].append(raw["robot0_joint_pos"])
        extra["ee_states"].append(np.concatenate([raw["robot0_eef_pos"], quat_to_axis_angle(raw["robot0_eef_quat"])]))
        kept.append(action)
        obs, success, _, _ = env.step(action)
    arrays = {k: np.stack(v) for k, v in images.items() if v}
    return arrays, np.asarray(kept, np.float32), {k: np.stack(v) for k, v in extra.items() if v}, bool(success), noops


def quat_to_axis_angle(quat: np.ndarray) -> np.ndarray:
    """(x, y, z, w) unit quaternion -> axis * angle [3] (robosuite's convention)."""
    x, y, z, w = (float(v) for v in quat)
    w = min(max(w, -1.0), 1.0)
    s = np.sqrt(1.0 - w * w)
    if s < 1e-12:
        return np.zeros(3)
    return np.array([x, y, z]) * 2.0 * np.arccos(w) / s


def read_libero_hdf5(
    src: str | Path, wrist: bool = True, replay: Replay | None = None, report: ReplayReport | None = None
) -> Iterator[Episode]:
    """Episodes of the files at src, one file open at a time. With `replay`, re-rendered replays of the
    successful demonstrations (counts go to `report`); `Episode.success` is then verified."""
    for path in libero_files(src):
        task = path.stem.removesuffix("_demo")
        with open_libero_file(path) as f:
            info = json.loads(f["data"].attrs.get("problem_info", "{}"))
            language = info.get("language_instruction") or task.replace("_", " ")
            keys = sorted(f["data"].keys(), key=lambda k: int(k.split("_")[-1]))
            if replay is None:
                for key in keys:
                    yield file_episode(f["data"][key], task, language, wrist)
                continue
            from vista_exp.envs import LIBERO, make_env

            env = make_env(
                LIBERO, replay.suite or find_suite(task, path), task, image_size=replay.image_size, wrist=wrist, fast_render=False, seed=0
            )  # OpenVLA: LIBERO's render settings, seeded once per task
            try:
                for key in keys:
                    demo = f["data"][key]
                    if "states" not in demo:
                        raise VistaError(
                            f"{key} of '{path}' has no `states`, which --replay starts from",
                            "replay LIBERO's original files, or import without --replay",
                        )
                    images, actions, extra, success, noops = replay_demo(env, demo["states"][()], demo["actions"][()], wrist)
                    if report is not None:
                        report.count(task, success and len(actions) > 0, noops)
                    if success and len(actions):
                        yield Episode(
                            images=images,
                            actions=actions,
                            language=language,
                            task=task,
                            success=True,
                            source="libero_hdf5_replay",
                            seed=-1,
                            extra=extra,
                        )
            finally:
                env.close()


def file_episode(demo: h5py.Group, task: str, language: str, wrist: bool) -> Episode:
    """One demonstration as the file holds it (frames rotated upright)."""
    images = {"image": np.stack([upright(x) for x in demo["obs"]["agentview_rgb"][()]])}
    if wrist and "eye_in_hand_rgb" in demo["obs"]:
        images["wrist"] = np.stack([upright(x) for x in demo["obs"]["eye_in_hand_rgb"][()]])
    extra = {s: demo["obs"][s][()] for s in STATES if s in demo["obs"]}
    return Episode(
        images=images,
        actions=demo["actions"][()].astype(np.float32),
        language=language,
        task=task,
        success=True,
        source="libero_hdf5",
        seed=-1,
        extra=extra,
    )
