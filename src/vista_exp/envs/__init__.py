"""Simulator adapters behind one interface (see base.py) and their scripted experts."""

from __future__ import annotations

from vista_exp.envs.base import SimEnv
from vista_exp.errors import VistaError

LIBERO_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")


def unknown_suite(suite: str) -> VistaError:
    from vista_exp.envs import metaworld_env

    return VistaError(f"unknown suite {suite!r}", f"use one of: {', '.join([*metaworld_env.SUITES, *LIBERO_SUITES])}")


def env_class(suite: str) -> type[SimEnv]:
    """The adapter class for a suite (its `action_dim` is a class attribute: no simulator is started)."""
    from vista_exp.envs import metaworld_env

    if suite in metaworld_env.SUITES:
        return metaworld_env.MetaWorldEnv
    if suite in LIBERO_SUITES:
        from vista_exp.envs import libero_env

        return libero_env.LiberoEnv
    raise unknown_suite(suite)


def make_env(suite: str, task: str | int, image_size: int = 128, **kw) -> SimEnv:
    """An environment for `task` of `suite` (a name, or its index in the suite as LIBERO numbers them)
    rendering [image_size, image_size, 3] images."""
    return env_class(suite)(suite, resolve_tasks(suite, [task])[0], image_size=image_size, **kw)


def task_names(suite: str) -> list[str]:
    from vista_exp.envs import metaworld_env

    if env_class(suite) is metaworld_env.MetaWorldEnv:
        return list(metaworld_env.SUITES[suite])
    from vista_exp.envs import libero_env

    return libero_env.task_names(suite)


def task_name(names: list[str], task) -> str | None:
    """A task given by name or by its index in the suite -> its name; None if the suite has no such task."""
    if (isinstance(task, int) and not isinstance(task, bool)) or str(task).isdigit():
        return names[int(task)] if 0 <= int(task) < len(names) else None
    return task if task in names else None


def resolve_tasks(suite: str, tasks) -> list[str]:
    """`tasks` (None or empty = every task of the suite) as names, checked against the suite's tasks.
    Each entry is a task name or the task's index in the suite (LIBERO's task ids: `data.tasks=[0,3]`)."""
    names = task_names(suite)
    given = list(tasks) if tasks else names
    chosen = [task_name(names, t) for t in given]
    unknown = [str(t) for t, name in zip(given, chosen) if name is None]
    if unknown:
        raise VistaError(
            f"unknown task(s) {unknown} for {suite}",
            f"use task names or ids 0..{len(names) - 1} of the suite: " + ", ".join(f"{i} {n}" for i, n in enumerate(names)),
        )
    return chosen


def make_expert(env: SimEnv):
    """The scripted expert for env's task: callable obs -> action [action_dim], with reset()."""
    from vista_exp.envs import metaworld_env

    if isinstance(env, metaworld_env.MetaWorldEnv):
        return metaworld_env.MetaWorldExpert(env)
    from vista_exp.envs import libero_planner

    return libero_planner.make_libero_expert(env)


__all__ = ["SimEnv", "env_class", "make_env", "make_expert", "resolve_tasks", "task_names", "LIBERO_SUITES"]
