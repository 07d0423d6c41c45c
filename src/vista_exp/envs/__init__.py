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


def make_env(suite: str, task: str, image_size: int = 128, **kw) -> SimEnv:
    """An environment for `task` of `suite` rendering [image_size, image_size, 3] images."""
    return env_class(suite)(suite, task, image_size=image_size, **kw)


def task_names(suite: str) -> list[str]:
    from vista_exp.envs import metaworld_env

    if env_class(suite) is metaworld_env.MetaWorldEnv:
        return list(metaworld_env.SUITES[suite])
    from vista_exp.envs import libero_env

    return libero_env.task_names(suite)


def resolve_tasks(suite: str, tasks) -> list[str]:
    """`tasks` (None or empty = every task of the suite), checked against the suite's task names."""
    names = task_names(suite)
    chosen = list(tasks) if tasks else names
    unknown = sorted(set(chosen) - set(names))
    if unknown:
        raise VistaError(f"unknown task(s) {unknown} for {suite}", f"use tasks of the suite: {', '.join(names)}")
    return chosen


def make_expert(env: SimEnv):
    """The scripted expert for env's task: callable obs -> action [action_dim], with reset()."""
    from vista_exp.envs import metaworld_env

    if isinstance(env, metaworld_env.MetaWorldEnv):
        return metaworld_env.MetaWorldExpert(env)
    from vista_exp.envs import libero_planner

    return libero_planner.make_libero_expert(env)


__all__ = ["SimEnv", "env_class", "make_env", "make_expert", "resolve_tasks", "task_names", "LIBERO_SUITES"]
