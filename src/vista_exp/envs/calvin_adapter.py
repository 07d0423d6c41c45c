"""CALVIN's simulator (calvin_env, PyBullet) behind the chain protocol (eval=calvin).

calvin_env installs from CALVIN's source, not from the package index (scripts/install_calvin.sh: calvin_env
and its tacto at the commits CALVIN pins); it is imported only here, when a CALVIN evaluation starts, and its
absence is one message with the install step. What CALVIN's evaluation adds to calvin_env (calvin_models:
the scene for a symbolic initial state, the task oracle's configuration) is envs/calvin_scene.py. The mapping:
a chain's symbolic initial state -> robot_obs and scene_obs (scene_for_initial_condition) -> env.reset; a
subtask's start -> env.get_info(); a step -> env.step with the policy's 7-DoF relative action (CALVIN's
convention: gripper +1 open, -1 close, as the imported store holds it); success -> the task oracle's
get_task_info_for_set(start, now, {subtask}).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vista_exp.envs.calvin_scene import ORACLE_TASKS, scene_for_initial_condition
from vista_exp.envs.calvin_world import CALVIN_WORLD, INSTRUCTIONS
from vista_exp.envs.chains import Chain
from vista_exp.errors import VistaError

INSTALL = (
    "install CALVIN's simulator from its source (it is not on PyPI): bash scripts/install_calvin.sh "
    "(calvin_env and tacto at the commits CALVIN pins; pybullet from PyPI); then set eval.dataset_path to the extracted dataset"
)


def import_calvin() -> tuple:
    """(calvin_env's get_env, its task oracle class Tasks), or one VistaError naming what is missing."""
    try:
        from calvin_env.envs.play_table_env import get_env
        from calvin_env.envs.tasks import Tasks
    except ImportError as err:
        raise VistaError(f"eval=calvin needs CALVIN's simulator calvin_env, which is not installed ({err})", INSTALL) from None
    return get_env, Tasks


def calvin_action(action: np.ndarray) -> np.ndarray:
    """[7] policy action -> what calvin_env.step takes: a float64 copy (calvin_env scales the array it is given in
    place, which would overwrite the policy's stored chunk) whose gripper is exactly +1 (open) or -1 (close):
    calvin_env asserts `gripper_action in (-1, 1)`, and a decoded bin centre (at most 0.996) or a continuous
    head's output is neither. A value above 0 opens, as CALVIN's released evaluation scripts round it."""
    out = np.array(action, dtype=np.float64, copy=True).reshape(-1)
    if out.shape != (7,):
        raise ValueError(f"a CALVIN action has 7 numbers, not {out.shape}")
    out[-1] = 1.0 if out[-1] > 0 else -1.0
    return out


class CalvinChainEnv:
    """CALVIN's D scene (the dataset's validation split) as a ChainEnv (envs/chains.py)."""

    name = "calvin"  # how reports name the simulator
    action_dim = 7
    world = CALVIN_WORLD

    @classmethod
    def from_eval(cls, e, render_size: int) -> CalvinChainEnv:
        """calvin_env on the dataset of an eval config (conf/eval/calvin.yaml)."""
        from omegaconf import OmegaConf

        return cls(None if OmegaConf.is_missing(e, "dataset_path") else e.dataset_path, image_size=render_size)

    def __init__(self, dataset_path, image_size: int | None = None):
        get_env, tasks = import_calvin()
        if dataset_path in (None, "???"):
            raise VistaError(
                "eval=calvin needs eval.dataset_path", "set eval.dataset_path to the extracted CALVIN dataset (e.g. task_ABC_D)"
            )
        validation = Path(str(dataset_path)).expanduser() / "validation"
        if not validation.is_dir():
            raise VistaError(f"'{validation}' does not exist", "point eval.dataset_path at the extracted dataset, which holds validation/")
        self.env = get_env(validation, show_gui=False)
        self.oracle = tasks(ORACLE_TASKS)
        self.image_size = image_size
        self.render = True

    def _image(self, obs: dict) -> np.ndarray:
        image = np.asarray(obs["rgb_obs"]["rgb_static"], np.uint8)
        if self.image_size and image.shape[0] != self.image_size:
            import cv2

            image = cv2.resize(image, (self.image_size, self.image_size), interpolation=cv2.INTER_AREA)
        return image

    def start(self, chain: Chain, number: int) -> np.ndarray:
        robot_obs, scene_obs = scene_for_initial_condition(dict(chain.initial_state))
        self.env.reset(robot_obs=robot_obs, scene_obs=scene_obs)
        return self._image(self.env.get_obs())

    def begin(self, task: str) -> None:
        self.start_info = self.env.get_info()

    def step(self, action: np.ndarray, render: bool = True) -> np.ndarray:
        obs, _, _, self.info = self.env.step(calvin_action(action))
        return self._image(obs)

    def achieved(self, task: str) -> bool:
        return len(self.oracle.get_task_info_for_set(self.start_info, self.info, {task})) > 0

    def instruction(self, task: str) -> str:
        return INSTRUCTIONS[task]

    def expert(self, task: str, earlier=()):
        raise VistaError("CALVIN has no scripted expert here", "evaluate a trained policy (policy=<folder>)")

    def close(self) -> None:
        self.env.close()
        # calvin_env's __del__ closes again, and pybullet raises on a second disconnect ("Exception ignored in")
        self.env.ownsPhysicsClient = False
