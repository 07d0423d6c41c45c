"""What every simulator adapter shares: the interface, the render backend, fast render settings.

An adapter is a SimEnv subclass named by its class path in the config (data.env for demonstrations and
training, eval.env for evaluation); nothing registers it. Interface (all suites):
    cls(suite, task, image_size=..., **options); cls.suites, cls.task_names(suite), cls.default_max_steps(suite)
    env.expert() -> the scripted expert of env's task (callable obs -> action [action_dim], with reset())
    env.reset(seed=None, init_state=None) -> obs
    env.step(action [action_dim], render=True) -> (obs, success: bool, done: bool, info: dict)
        render=False skips the camera images of this step (obs then has no image keys): rendering is most of a
        step's cost, and an evaluation looks at a frame only where the policy is queried. Physics, success and
        every later frame are unchanged.
    env.instruction: str, env.action_dim: int, env.task: str, env.max_steps: int, env.close()
    obs["image"]: the upright main camera, uint8 [image_size, image_size, 3]; other cameras and
    proprioception under other keys.
"""

from __future__ import annotations

import os

import numpy as np

from vista_exp.errors import VistaError

GL_BACKENDS = ("egl", "osmesa")


def ensure_gl_backend() -> str:
    """Pick MuJoCo's offscreen backend before mujoco is imported (default: egl)."""
    backend = os.environ.setdefault("MUJOCO_GL", "egl")
    if backend not in GL_BACKENDS + ("glfw",):
        raise VistaError(
            f"MUJOCO_GL={backend!r} is not an offscreen rendering backend",
            "set MUJOCO_GL=egl (Mesa's libEGL: apt-get install libegl1) or MUJOCO_GL=osmesa (apt-get install libosmesa6)",
        )
    return backend


def render_backend_error(err: Exception) -> VistaError:
    backend = os.environ.get("MUJOCO_GL", "egl")
    return VistaError(
        f"MuJoCo could not open an offscreen context with MUJOCO_GL={backend} ({type(err).__name__}: {err})",
        "install a backend and select it: MUJOCO_GL=egl (apt-get install libegl1 libgl1) or MUJOCO_GL=osmesa (apt-get install libosmesa6)",
    )


def fast_render_model(model) -> None:
    """No shadow map and no multisampling: 3-10x faster CPU rendering (set before the context exists)."""
    model.vis.quality.shadowsize = 0
    model.vis.quality.offsamples = 0


def fast_render_xml(xml: str) -> str:
    """An MJCF model with fast_render_model's settings written into it (<visual><quality>), for simulators that
    compile the model and build its render context in one go."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(xml)
    visual = root.find("visual")
    if visual is None:
        visual = ET.SubElement(root, "visual")
    quality = visual.find("quality")
    if quality is None:
        quality = ET.SubElement(visual, "quality")
    quality.set("shadowsize", "0")
    quality.set("offsamples", "0")
    return ET.tostring(root, encoding="unicode")


def fast_render_scene(scene) -> None:
    """Switch off shadows and reflections on an mjvScene."""
    import mujoco

    scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0


def upright(frame: np.ndarray) -> np.ndarray:
    """Both simulators render upside down: rotate 180 degrees."""
    return np.ascontiguousarray(frame[::-1, ::-1])


class SimEnv:
    """Base class: subclasses set suites, task, instruction, action_dim, max_steps and implement the rest."""

    suites: tuple[str, ...] = ()  # the suites this adapter plays (a suite is a named set of tasks)
    suite: str
    task: str
    instruction: str
    action_dim: int
    max_steps: int
    # whether an episode depends only on its own seed, not on what the simulator played before it (evaluation
    # may then resume after any finished episode; otherwise a cut-off task is played again from its start)
    episodes_independent: bool = False
    # the simulator's own packages: the evaluation's forkserver imports them once, and every simulator slot it
    # forks starts with them loaded (imports only: no GL context or simulator exists before the fork)
    simulator_modules: tuple[str, ...] = ()

    @classmethod
    def check_suite(cls, suite: str) -> None:
        if suite not in cls.suites:
            raise VistaError(
                f"unknown suite {suite!r} for {cls.__name__}",
                f"use one of its suites: {', '.join(cls.suites)} (or the eval/data group of the simulator that plays {suite})",
            )

    @classmethod
    def task_names(cls, suite: str) -> list[str]:
        """The suite's tasks in its own order (a task's index in it is its id: data.tasks=[0,3])."""
        raise NotImplementedError

    @classmethod
    def instructions(cls, suite: str) -> dict[str, str]:
        """task -> its language instruction, without building a simulator (a snapshot's vocabulary covers every
        task of a suite: vista-snapshot init)."""
        raise VistaError(
            f"{cls.__name__} knows its tasks' instructions only once it builds them",
            "make the snapshot's vocabulary from a simulator whose adapter lists its instructions (Meta-World's does)",
        )

    @classmethod
    def default_max_steps(cls, suite: str) -> int:
        """The suite's step limit per episode (the policy's budget under the evaluation protocol)."""
        raise NotImplementedError

    def expert(self):
        """The scripted expert of this env's task: callable obs -> action [action_dim], with reset()."""
        raise VistaError(f"{type(self).__name__} has no scripted expert", "import demonstrations instead (vista-import)")

    def reset(self, seed: int | None = None, init_state=None) -> dict:
        """seed: seeds this reset (a fresh random scene); None keeps the environment's random stream going.
        init_state: a fixed initial state to restore (LIBERO's evaluation states)."""
        raise NotImplementedError

    def step(self, action, render: bool = True) -> tuple[dict, bool, bool, dict]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def make_render_current(self) -> None:
        """Make the env's own GL context current again after another renderer used the thread's context."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape[0] != self.action_dim:
            raise VistaError(
                f"{self.suite} expects {self.action_dim}-dimensional actions, got {a.shape[0]}",
                f"use a policy trained on {self.action_dim}-DoF data for {self.suite}",
            )
        if not np.isfinite(a).all():
            raise VistaError(f"the action {a.tolist()} has NaN or inf", "check the policy's normalization statistics")
        return a
