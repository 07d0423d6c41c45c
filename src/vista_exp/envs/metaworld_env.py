"""Meta-World (MT10 / MT50) adapter: 4-DoF actions (end-effector xyz delta + gripper) in [-1, 1].

Meta-World ships no language, so each task has one hand-written instruction. Object and goal
positions come from the task's random vector, drawn here from the reset seed so that any episode
can be regenerated exactly from its seed (Meta-World's own reset ignores its seed argument).
"""

from __future__ import annotations

import pickle

import numpy as np

from vista_exp.envs.base import (
    SimEnv,
    ensure_gl_backend,
    fast_render_model,
    fast_render_scene,
    render_backend_error,
    upright,
)
from vista_exp.errors import VistaError

INSTRUCTIONS = {
    "assembly-v3": "put the ring on the peg",
    "basketball-v3": "dunk the ball into the basket",
    "bin-picking-v3": "move the puck from one bin to the other",
    "box-close-v3": "put the lid on the box",
    "button-press-topdown-v3": "press the button from the top",
    "button-press-topdown-wall-v3": "press the button behind the wall from the top",
    "button-press-v3": "press the button",
    "button-press-wall-v3": "press the button behind the wall",
    "coffee-button-v3": "push the button on the coffee machine",
    "coffee-pull-v3": "pull the mug from the coffee machine",
    "coffee-push-v3": "push the mug under the coffee machine",
    "dial-turn-v3": "turn the dial",
    "disassemble-v3": "pick the ring off the peg",
    "door-close-v3": "close the door",
    "door-lock-v3": "lock the door",
    "door-open-v3": "open the door",
    "door-unlock-v3": "unlock the door",
    "hand-insert-v3": "put the hand into the hole",
    "drawer-close-v3": "close the drawer",
    "drawer-open-v3": "open the drawer",
    "faucet-open-v3": "turn the faucet on",
    "faucet-close-v3": "turn the faucet off",
    "hammer-v3": "hammer the nail into the wall",
    "handle-press-side-v3": "press the handle down from the side",
    "handle-press-v3": "press the handle down",
    "handle-pull-side-v3": "pull the handle up from the side",
    "handle-pull-v3": "pull the handle up",
    "lever-pull-v3": "pull the lever up",
    "pick-place-wall-v3": "pick up the puck and place it behind the wall",
    "pick-out-of-hole-v3": "pick the puck out of the hole",
    "pick-place-v3": "pick up the puck and place it at the goal",
    "plate-slide-v3": "slide the plate into the goal",
    "plate-slide-side-v3": "slide the plate sideways into the goal",
    "plate-slide-back-v3": "slide the plate back out of the goal",
    "plate-slide-back-side-v3": "slide the plate sideways out of the goal",
    "peg-insert-side-v3": "insert the peg into the hole from the side",
    "peg-unplug-side-v3": "unplug the peg from the side",
    "soccer-v3": "kick the ball into the goal",
    "stick-push-v3": "push the box with the stick",
    "stick-pull-v3": "pull the box with the stick",
    "push-v3": "push the puck to the goal",
    "push-wall-v3": "push the puck around the wall to the goal",
    "push-back-v3": "push the puck back to the goal",
    "reach-v3": "reach the red goal",
    "reach-wall-v3": "reach the red goal behind the wall",
    "shelf-place-v3": "place the puck on the shelf",
    "sweep-into-v3": "sweep the puck into the hole",
    "sweep-v3": "sweep the puck off the table",
    "window-open-v3": "open the window",
    "window-close-v3": "close the window",
}
MT10 = [
    "reach-v3",
    "push-v3",
    "pick-place-v3",
    "door-open-v3",
    "drawer-open-v3",
    "drawer-close-v3",
    "button-press-topdown-v3",
    "peg-insert-side-v3",
    "window-open-v3",
    "window-close-v3",
]
SUITES = {"metaworld_mt10": MT10, "metaworld_mt50": sorted(INSTRUCTIONS)}
CAMERAS = ("corner", "corner2", "corner3", "corner4", "topview", "behindGripper", "gripperPOV")


class MetaWorldEnv(SimEnv):
    suites = tuple(SUITES)
    action_dim = 4
    episodes_independent = True  # every reset is seeded afresh (eval.seed_base + i): the history does not matter
    simulator_modules = ("mujoco", "metaworld.env_dict")

    def __init__(
        self,
        suite: str,
        task: str,
        image_size: int = 128,
        camera: str = "corner",
        extra_cameras: tuple[str, ...] = (),
        max_steps: int = 500,
        fast_render: bool = True,
    ):
        if task not in self.task_names(suite):
            raise VistaError(f"unknown task {task!r} for {suite}", f"use one of: {', '.join(SUITES[suite])}")
        for cam in (camera, *extra_cameras):
            if cam not in CAMERAS:
                raise VistaError(f"unknown Meta-World camera {cam!r}", f"use one of: {', '.join(CAMERAS)}")
        ensure_gl_backend()
        import metaworld.env_dict

        self.suite, self.task, self.max_steps = suite, task, int(max_steps)
        self.instruction = INSTRUCTIONS[task]
        self.image_size, self.camera, self.extra_cameras = int(image_size), camera, tuple(extra_cameras)
        cls = metaworld.env_dict.ALL_V3_ENVIRONMENTS[task]
        self._env = cls(render_mode="rgb_array", camera_name=camera, width=self.image_size, height=self.image_size)
        self._env.max_path_length = self.max_steps + 1  # our own step limit decides the episode end
        if fast_render:
            fast_render_model(self._env.model)
        try:
            viewer = self._env.mujoco_renderer._get_viewer("rgb_array")
        except Exception as err:  # EGL/OSMesa failures surface as assorted library errors
            raise render_backend_error(err) from err
        if fast_render:
            fast_render_scene(viewer.scn)
        self._steps = 0
        self._state = None

    def random_init_state(self, seed: int) -> np.ndarray:
        """The task's random vector (object / goal positions) for `seed`: Meta-World's own draw, a uniform
        vector over the task's reset space redrawn from the same seeded stream until the task accepts it.

        21 tasks (reach, push, pick-place, ...) reject vectors whose object and goal lie too close and draw
        again inside reset_model; handed such a vector frozen, their reset loops forever. So the draw runs
        through the task's own reset_model with a seeded generator, as Meta-World's benchmark builds its
        tasks, and keeps the last vector drawn. A vector accepted at once is the plain first draw."""
        env = self._env
        saved = (env._np_random, env._freeze_rand_vec, env.seeded_rand_vec, env._last_rand_vec)
        try:
            env._np_random, env._freeze_rand_vec, env.seeded_rand_vec = np.random.default_rng(seed), False, True
            env.reset_model()
            return np.array(env._last_rand_vec, dtype=np.float64)
        finally:
            env._np_random, env._freeze_rand_vec, env.seeded_rand_vec, env._last_rand_vec = saved

    def _render(self, camera: str) -> np.ndarray:
        renderer = self._env.mujoco_renderer
        renderer.camera_id = self._env.model.camera(camera).id
        return upright(renderer.render("rgb_array"))

    def _obs(self, state: np.ndarray, render: bool = True) -> dict:
        obs = {"state": state.astype(np.float32)}
        if not render:
            return obs
        obs["image"] = self._render(self.camera)
        for cam in self.extra_cameras:
            obs[f"image_{cam}"] = self._render(cam)
        return obs

    @classmethod
    def task_names(cls, suite: str) -> list[str]:
        cls.check_suite(suite)
        return list(SUITES[suite])

    @classmethod
    def instructions(cls, suite: str) -> dict[str, str]:
        return {task: INSTRUCTIONS[task] for task in cls.task_names(suite)}

    @classmethod
    def default_max_steps(cls, suite: str) -> int:
        return 500

    def expert(self) -> MetaWorldExpert:
        return MetaWorldExpert(self)

    def reset(self, seed: int | None = None, init_state=None) -> dict:
        import metaworld

        vec = np.asarray(init_state) if init_state is not None else self.random_init_state(0 if seed is None else seed)
        # as in the MT benchmarks: fully observable, so the goal is in the state the experts read
        data = {"env_cls": type(self._env), "rand_vec": vec, "partially_observable": False}
        self._env.set_task(metaworld.Task(env_name=self.task, data=pickle.dumps(data)))
        state, _ = self._env.reset()
        self._steps, self._state = 0, state
        return self._obs(state)

    def step(self, action, render: bool = True) -> tuple[dict, bool, bool, dict]:
        a = np.clip(self.check_action(action), -1.0, 1.0)
        state, reward, _, _, info = self._env.step(a)
        self._steps += 1
        self._state = state
        success = bool(info.get("success", 0.0) > 0)
        return self._obs(state, render), success, success or self._steps >= self.max_steps, {"reward": float(reward), **info}

    @property
    def state(self) -> np.ndarray:
        return self._state

    def mujoco_handles(self):
        """(MjModel, MjData, main camera name): what the track oracle projects with."""
        return self._env.model, self._env.data, self.camera

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None


class MetaWorldExpert:
    """Meta-World's shipped scripted policy for a task, reading the 39-dim state."""

    def __init__(self, env: MetaWorldEnv):
        from metaworld.policies import ENV_POLICY_MAP

        self.env = env
        self.policy = ENV_POLICY_MAP[env.task]()

    def reset(self) -> None:
        pass

    def __call__(self, obs: dict) -> np.ndarray:
        return np.clip(self.policy.get_action(self.env.state), -1.0, 1.0).astype(np.float32)
