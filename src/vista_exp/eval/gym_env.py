"""One evaluation slot as a gymnasium Env, so that gymnasium's vector envs run the simulators: AsyncVectorEnv in
subprocesses, SyncVectorEnv (one slot) in the runner's own process.

A slot plays the episodes it is given one after another: `begin(assignments)` (through AsyncVectorEnv.call,
which every slot receives) starts slot i's next episode, assignments[i] = (task, seed, fresh) or None to
carry on. Starting an episode builds a new simulator when `fresh` (a job's first episode), resets it (a seed, or the
suite's fixed initial state number `seed`), and plays the protocol's wait steps. `step` advances the
episode; once it has ended the slot idles (steps are ignored and cost nothing) until it is given another.
A step's action carries one extra entry, [action_dim + 1]: 1 when the runner will look at the frame after this
step (the policy is queried next, or a video is recorded), 0 to skip rendering it (SimEnv.step(render=False));
the obs of an unobserved step repeats the last rendered frame, and info["observed"] says which it is.
The vector env runs with autoreset disabled: the runner, not gymnasium, decides what each slot plays next.
"""

from __future__ import annotations

import os
import signal
import time

import gymnasium as gym
import numpy as np


class EvalSlotEnv(gym.Env):
    """obs: {"image": uint8 [S, S, 3]}; info: success, sim_seconds (this call's simulator time), idle."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        slot: int,
        env: str,
        suite: str,
        render_size: int,
        env_options: dict,
        init_states: bool,
        env_seed: int | None,
        wait_steps: int,
        wait_action: tuple[float, ...],
        in_subprocess: bool = True,
    ):
        """in_subprocess: this slot runs in an AsyncVectorEnv subprocess (False: in the runner's own process)."""
        from vista_exp.envs import env_class
        from vista_exp.workers import exit_when_orphaned

        if in_subprocess:
            # in an AsyncVectorEnv subprocess: a dead parent reads as EOF only while the slot waits on its pipe,
            # so a simulator stuck inside a step or reset would outlive the evaluation and hold a core
            exit_when_orphaned(os.getppid())
            # Ctrl-C reaches the whole process group: the runner handles it and terminates the slots (vector.py), so
            # a slot that raised KeyboardInterrupt itself would only add gymnasium's error report to the terminal
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        self.slot, self.env_path, self.suite = slot, env, suite
        self.render_size, self.env_options = int(render_size), dict(env_options)
        self.init_states, self.env_seed = bool(init_states), env_seed
        self.wait_steps, self.wait_action = int(wait_steps), np.asarray(wait_action)
        dim = env_class(env).action_dim
        self.observation_space = gym.spaces.Dict({"image": gym.spaces.Box(0, 255, (self.render_size, self.render_size, 3), np.uint8)})
        self.action_space = gym.spaces.Box(-np.inf, np.inf, (dim + 1,), np.float64)  # the action, then the observe flag
        self.env, self.task, self.init, self.obs, self.active, self.expert = None, None, None, None, False, None

    def _empty(self) -> dict:
        return {"image": np.zeros((self.render_size, self.render_size, 3), np.uint8)}

    def begin(self, assignments: list):
        """begin_episode, with a user error (a missing render backend, a wrong task) returned as
        ("error", problem, fix) for the runner to raise: raised here, gymnasium would log its traceback."""
        from vista_exp.errors import VistaError

        try:
            return self.begin_episode(assignments)
        except VistaError as err:
            return ("error", err.problem, err.fix)

    def begin_episode(self, assignments: list) -> tuple[dict, str, float] | None:
        """Start assignments[self.slot] = (task, seed, fresh: a new simulator): (obs, instruction, simulator
        seconds); None when this slot is not assigned."""
        episode = assignments[self.slot]
        if episode is None:
            return None
        task, seed, fresh = episode
        start = time.perf_counter()
        if fresh or task != self.task:  # every job starts in a new simulator
            from vista_exp.envs import make_env

            if self.env is not None:
                self.env.close()
            self.env = make_env(self.env_path, self.suite, task, image_size=self.render_size, **self.env_options)
            self.task = task
            self.init = self.env.init_states() if self.init_states else None
        # a fixed initial state keeps the simulator's own random stream (seeded once, at creation, with env_seed)
        obs = self.env.reset(
            seed=None if self.init is not None and self.env_seed is not None else seed,
            init_state=None if self.init is None else self.init[seed],
        )
        for k in range(self.wait_steps):  # let objects settle (OpenVLA's LIBERO protocol); not part of the budget
            obs, _, _, _ = self.env.step(self.wait_action, render=k == self.wait_steps - 1)
        self.obs, self.active, self.expert = {"image": obs["image"]}, True, None
        return self.obs, self.env.instruction, time.perf_counter() - start

    def expert_chunk(self, wanted: list[bool]) -> np.ndarray | None:
        """The scripted expert's chunk [H, D] (eval/expert.py; the expert reads the simulator state, which lives
        in this process); None when this slot was not asked."""
        from vista_exp.eval.expert import ScriptedExpert

        if not wanted[self.slot]:
            return None
        if self.expert is None:
            self.expert = self.env.expert()
            self.expert.reset()
        return ScriptedExpert().chunk(self.expert)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.active = False
        return self._empty(), {}

    def step(self, action):
        if not self.active:
            return (
                self.obs if self.obs is not None else self._empty(),
                0.0,
                True,
                False,
                {"idle": True, "success": False, "sim_seconds": 0.0, "observed": False},
            )
        from vista_exp.errors import VistaError

        action, observe = np.asarray(action)[:-1], bool(action[-1])
        start = time.perf_counter()
        try:
            obs, success, done, _ = self.env.step(action, render=observe)
        except VistaError as err:  # e.g. a non-finite action: ends the episode; the runner raises it
            self.active = False
            return (
                self.obs,
                0.0,
                True,
                False,
                {"idle": False, "success": False, "sim_seconds": 0.0, "observed": False, "error": f"{err.problem}\x00{err.fix}"},
            )
        if observe:
            self.obs = {"image": obs["image"]}
        self.active = not done
        return (
            self.obs,
            float(success),
            bool(done),
            False,
            {"idle": False, "success": bool(success), "observed": observe, "sim_seconds": time.perf_counter() - start},
        )

    def close(self):
        if self.env is not None:
            self.env.close()
            self.env = None
