"""Episode collection shared by demonstration generation and evaluation."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

NOOP_EPS = 1e-4


@dataclass
class Trajectory:
    """frames [T,H,W,3] uint8 per camera, actions [T,D]; success and step count of the episode."""

    frames: dict[str, list[np.ndarray]] = field(default_factory=dict)
    actions: list[np.ndarray] = field(default_factory=list)
    success: bool = False
    steps: int = 0
    extra: dict[str, list[np.ndarray]] = field(default_factory=dict)  # per-frame arrays, e.g. the track oracle's


def is_noop(action: np.ndarray, prev_action: np.ndarray | None) -> bool:
    """OpenVLA's rule: all but the gripper ~0 and the gripper unchanged from the previous action."""
    if prev_action is None:
        return bool(np.linalg.norm(action[:-1]) < NOOP_EPS)
    return bool(np.linalg.norm(action[:-1]) < NOOP_EPS and action[-1] == prev_action[-1])


def noop_mask(actions: np.ndarray) -> np.ndarray:
    """bool [T]: True where the step is a no-op by OpenVLA's rule, compared with the last step kept (as
    OpenVLA's LIBERO regeneration does: a dropped step is never the reference for the next one)."""
    noop = np.zeros(len(actions), bool)
    last = None
    for t in range(len(actions)):
        noop[t] = is_noop(actions[t], last)
        if not noop[t]:
            last = actions[t]
    return noop


def run_expert_episode(env, expert, seed: int, cameras: tuple[str, ...] = ("image",), init_state=None, recorder=None) -> Trajectory:
    """Roll the scripted expert out from reset(seed); frames are the observations each action was taken from.
    A recorder (`OracleRecorder`) adds its arrays for every frame to `extra`. With no cameras and no recorder
    the steps after the reset render nothing (the experts act on the simulator's state)."""
    obs = env.reset(seed=seed, init_state=init_state)
    expert.reset()
    if recorder is not None:
        recorder.reset(obs)
    traj = Trajectory(frames={c: [] for c in cameras})
    render = bool(cameras) or recorder is not None
    for _ in range(env.max_steps):
        action = np.asarray(expert(obs), np.float32)
        for c in cameras:
            traj.frames[c].append(obs[c])
        if recorder is not None:
            for k, v in recorder.record().items():
                traj.extra.setdefault(k, []).append(v)
        traj.actions.append(action)
        obs, success, done, _ = env.step(action, render=render)
        traj.steps += 1
        if done:
            traj.success = success
            break
    return traj
