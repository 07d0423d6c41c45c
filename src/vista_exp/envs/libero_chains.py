"""CALVIN-style long-horizon chains on LIBERO-90 scenes (eval=libero_chains).

A LIBERO-90 scene (KITCHEN_SCENE3, LIVING_ROOM_SCENE2, ...) holds several tasks over one set of objects and
fixtures. A chain plays some of them one after another in one simulator, without a reset: the scene is
built from the scene's first task's BDDL file and starts from one of that task's fixed initial states (chain
k from state k mod 50, after the LIBERO protocol's wait steps); each subtask is judged by its own BDDL goal
(LIBERO's predicates, evaluated on the live scene). The chains are drawn by eval/chains.py from a symbolic
world of the scene: a subtask applies while none of its goal predicates holds yet and makes them hold, so a
chain never asks for what an earlier subtask already did (no two pick-and-place subtasks of one object, no
"turn on the stove and put the pan on it" after "turn on the stove").
"""

from __future__ import annotations

import os
import re

import numpy as np

from vista_exp.envs.chains import Chain, ChainWorld, Transition
from vista_exp.errors import VistaError

SUITE = "libero_90"


def scene_of(task: str) -> str:
    """KITCHEN_SCENE3_turn_on_the_stove -> KITCHEN_SCENE3."""
    match = re.match(r"^([A-Z_]+_SCENE\d+)_", task)
    if not match:
        raise VistaError(f"{task!r} is not a LIBERO-90 scene task", "use a task of libero_90 (e.g. LIVING_ROOM_SCENE2_...)")
    return match.group(1)


def scene_tasks(scene: str) -> list[str]:
    """The scene's tasks, in LIBERO-90's order."""
    from vista_exp.envs.libero_env import LiberoEnv

    names = LiberoEnv.task_names(SUITE)
    tasks = [t for t in names if scene_of(t) == scene]
    if not tasks:
        scenes = sorted({scene_of(t) for t in names})
        raise VistaError(f"LIBERO-90 has no scene {scene!r}", f"use one of: {', '.join(scenes)}")
    return tasks


def parse_task(task: str) -> dict:
    """A task's BDDL problem (LIBERO's parser): goal_state [[predicate, *objects]], obj_of_interest, language."""
    from libero.libero import get_libero_path
    from libero.libero.envs.bddl_utils import robosuite_parse_problem

    from vista_exp.envs.libero_env import _benchmark

    bench = _benchmark(SUITE)
    names = [bench.get_task(i).name for i in range(bench.n_tasks)]
    info = bench.get_task(names.index(task))
    problem = robosuite_parse_problem(os.path.join(get_libero_path("bddl_files"), info.problem_folder, info.bddl_file))
    return {"goal": [tuple(p) for p in problem["goal_state"]], "interest": tuple(problem["obj_of_interest"]), "language": info.language}


def scene_world(scene: str, problems: dict[str, dict] | None = None) -> ChainWorld:
    """The scene's tasks as a symbolic world over their goal predicates (one initial state: none holds)."""
    problems = problems or {t: parse_task(t) for t in scene_tasks(scene)}
    predicates = sorted({" ".join(p) for prob in problems.values() for p in prob["goal"]})
    tasks = {
        t: (Transition({" ".join(p): 0 for p in prob["goal"]}, {" ".join(p): 1 for p in prob["goal"]}),) for t, prob in problems.items()
    }
    return ChainWorld(
        tasks=tasks, categories={t: i for i, t in enumerate(tasks)}, domain={p: (0,) for p in predicates}, keep=lambda values: True
    )


class LiberoChainEnv:
    """One LIBERO-90 scene behind the chain protocol (envs/chains.py ChainEnv)."""

    name = "libero"  # how reports name the simulator
    action_dim = 7

    @classmethod
    def from_eval(cls, e, render_size: int) -> LiberoChainEnv:
        """The scene of an eval config (conf/eval/libero_chains.yaml), rendering render_size-px frames."""
        return cls(
            str(e.scene),
            image_size=render_size,
            fast_render=bool(e.fast_render),
            seed=e.env_seed,
            wait_steps=int(e.wait_steps),
            wait_action=tuple(float(x) for x in e.wait_action),
        )

    def __init__(
        self,
        scene: str,
        image_size: int = 128,
        fast_render: bool = True,
        seed: int | None = 0,
        wait_steps: int = 10,
        wait_action: tuple[float, ...] = (0, 0, 0, 0, 0, 0, -1.0),
    ):
        from vista_exp.envs.libero_env import LiberoEnv

        self.scene, self.tasks = scene, scene_tasks(scene)
        self.problems = {t: parse_task(t) for t in self.tasks}
        self.world = scene_world(scene, self.problems)
        # a chain has no step limit of its own: each subtask's budget is the protocol's (steps_per_subtask)
        self.env = LiberoEnv(SUITE, self.tasks[0], image_size=image_size, max_steps=10**9, fast_render=fast_render, seed=seed)
        self.init = self.env.init_states()
        self.wait_steps, self.wait_action = int(wait_steps), np.asarray(wait_action, np.float64)
        self.render = True  # False: skip rendering (a controller that does not look, the scripted expert)

    def start(self, chain: Chain, number: int) -> np.ndarray:
        unknown = [t for t in chain.tasks if t not in self.problems]
        if unknown:
            raise VistaError(f"chain {number} names tasks outside {self.scene}: {unknown}", f"use tasks of {self.scene}: {self.tasks}")
        obs = self.env.reset(init_state=self.init[number % len(self.init)])
        self.played: list[str] = []
        for k in range(self.wait_steps):  # objects settle (OpenVLA's LIBERO protocol)
            obs, _, _, _ = self.env.step(self.wait_action, render=self.render and k == self.wait_steps - 1)
        self.start_quat = np.array(self.env.raw_obs["robot0_eef_quat"])  # the planner's reference pose for every subtask
        return obs.get("image")  # None where nothing was rendered

    def begin(self, task: str) -> None:
        # LIBERO's goals are predicates on the scene now: the start needs no snapshot, only the chain so far
        self.earlier = tuple(self.played)
        self.played.append(task)

    def step(self, action: np.ndarray, render: bool = True) -> np.ndarray | None:
        obs, _, _, _ = self.env.step(action, render=self.render and render)
        return obs.get("image")  # None where nothing was rendered

    def holds(self, task: str) -> bool:
        """Whether every predicate of the task's BDDL goal holds in the scene now (LIBERO's own predicate code)."""
        inner = self.env._env.env
        return all(inner._eval_predicate(list(p)) for p in self.problems[task]["goal"])

    def achieved(self, task: str) -> bool:
        return self.holds(task)

    def instruction(self, task: str) -> str:
        return self.problems[task]["language"]

    def expert(self, task: str, earlier: tuple[str, ...] = ()):
        """The scripted pick-and-place planner for this subtask's object and destination; `earlier`: the chain's
        subtasks before it, whose objects already sit in the destination (the planner puts this one beside them)."""
        from vista_exp.envs.libero_planner import LiberoPickPlaceExpert

        obj, dest = self.problems[task]["interest"]
        placed = tuple(self.problems[t]["interest"][0] for t in earlier if self.problems[t]["interest"][1] == dest)
        return LiberoPickPlaceExpert(self.env, interest=(obj, dest), task=task, base_quat=self.start_quat, placed=placed)

    def close(self) -> None:
        self.env.close()
