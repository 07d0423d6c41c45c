"""`policy=expert`: each simulator's scripted expert behind the policy interface, with every `eval=` (it checks
the evaluation loop itself, with no model). The expert reads the simulator's state, not images, so it acts
where the simulator lives: the runner asks each simulator slot for its chunk (EvalSlotEnv.expert_chunk), and a
chain evaluation asks its scene's planner at every step."""

from __future__ import annotations

import numpy as np

from vista_exp.snapshots import EXPERT


class ScriptedExpert:
    """The policy `policy=expert` names. horizon: its chunk's length, as a trained policy's (H = 8)."""

    horizon = 8

    def __repr__(self) -> str:
        return EXPERT

    def chunk(self, planner) -> np.ndarray:
        """planner: a simulator's scripted expert (obs -> action [D]). Its current action repeated over a chunk
        [H, D]: receding horizon control with a short execute_horizon still lets Meta-World's P-controllers
        succeed; LIBERO's waypoint planner needs a fresh action at every step (eval.execute_horizon=1: 2 of 2
        LIBERO-Spatial task-0 episodes succeed, 0 of 1 at 4)."""
        action = np.asarray(planner({}), np.float32)
        return np.repeat(action[None], self.horizon, axis=0)


def is_expert(policy) -> bool:
    """Whether `policy` (a loaded policy, or a policy= value) is the scripted expert."""
    return isinstance(policy, ScriptedExpert) or (isinstance(policy, str) and policy == EXPERT)
