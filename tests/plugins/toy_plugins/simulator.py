"""A simulator the framework does not ship: a point moves on a plane towards a goal dot; the image shows both.

Suite toy_reach, tasks reach-left and reach-right (where the goal is); actions [dx, dy, gripper] in [-1, 1]
(a step moves the point by 0.05 x [dx, dy]; the gripper is ignored). Success: within 0.06 of the goal."""

from __future__ import annotations

import numpy as np

from vista_exp.envs.base import SimEnv
from vista_exp.errors import VistaError

GOALS = {"reach-left": (0.2, 0.5), "reach-right": (0.8, 0.5)}
INSTRUCTIONS = {"reach-left": "move to the dot on the left", "reach-right": "move to the dot on the right"}
STEP, REACHED = 0.05, 0.06


class ReachDotEnv(SimEnv):
    suites = ("toy_reach",)
    action_dim = 3
    episodes_independent = True  # every reset is seeded

    def __init__(self, suite: str, task: str, image_size: int = 32, max_steps: int = 40, fast_render: bool = True):
        self.check_suite(suite)
        if task not in GOALS:
            raise VistaError(f"unknown task {task!r} for {suite}", f"use one of: {', '.join(GOALS)}")
        self.suite, self.task, self.instruction = suite, task, INSTRUCTIONS[task]
        self.image_size, self.max_steps = int(image_size), int(max_steps)
        self.goal = np.array(GOALS[task])
        self.position, self.steps = np.zeros(2), 0

    @classmethod
    def task_names(cls, suite: str) -> list[str]:
        cls.check_suite(suite)
        return list(GOALS)

    @classmethod
    def default_max_steps(cls, suite: str) -> int:
        return 40

    def expert(self):
        return ReachDotExpert(self)

    def render_image(self) -> np.ndarray:
        """uint8 [S, S, 3]: the goal as a red square, the point as a blue one."""
        s = self.image_size
        image = np.full((s, s, 3), 255, np.uint8)
        for (x, y), colour in ((self.goal, (220, 30, 30)), (self.position, (30, 30, 220))):
            r, c = int(round(y * (s - 1))), int(round(x * (s - 1)))
            image[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2] = colour
        return image

    def observe(self, render: bool) -> dict:
        obs = {"state": np.concatenate([self.position, self.goal])}
        if render:
            obs["image"] = self.render_image()
        return obs

    def reset(self, seed: int | None = None, init_state=None) -> dict:
        rng = np.random.default_rng(seed)
        self.position, self.steps = rng.uniform(0.35, 0.65, 2), 0
        return self.observe(True)

    def step(self, action, render: bool = True):
        a = np.clip(self.check_action(action), -1.0, 1.0)
        self.position = np.clip(self.position + STEP * a[:2], 0.0, 1.0)
        self.steps += 1
        success = bool(np.linalg.norm(self.position - self.goal) < REACHED)
        return self.observe(render), success, success or self.steps >= self.max_steps, {}

    def close(self) -> None:
        pass


class ReachDotExpert:
    """Heads straight for the goal at full speed."""

    def __init__(self, env: ReachDotEnv):
        self.env = env

    def reset(self) -> None:
        pass

    def __call__(self, obs: dict) -> np.ndarray:
        direction = np.clip((self.env.goal - self.env.position) / STEP, -1.0, 1.0)
        return np.array([*direction, -1.0], np.float32)
