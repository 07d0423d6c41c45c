"""Simulator adapters behind one interface (see base.py) and their scripted experts."""

from __future__ import annotations

from vista_exp.envs.base import SimEnv
from vista_exp.errors import VistaError

LIBERO_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")


def unknown_suite(suite: str) -> VistaError:
    from vista_exp.envs import metaworld_env

    return VistaError(f"unknown suite {suite!r}", f"use one of: {', '.join([*metaworld_env.SUITES, *LIBERO_SUITES])}")


def make_env(suite: str, task: str, image_size: int = 128, **kw) -> SimEnv:
    """An environment for `task` of `suite` rendering [image_size, image_size, 3] images."""
    from vista_exp.envs import metaworld_env

    if suite in metaworld_env.SUITES:
        return metaworld_env.MetaWorldEnv(suite, task, image_size=image_size, **kw)
    if suite in LIBERO_SUITES:
        from vista_exp.envs import libero_env

        return libero_env.LiberoEnv(suite, task, image_size=image_size, **kw)
    raise unknown_suite(suite)


def task_names(suite: str) -> list[str]:
    from vista_exp.envs import metaworld_env

    if suite in metaworld_env.SUITES:
        return list(metaworld_env.SUITES[suite])
    if suite in LIBERO_SUITES:
        from vista_exp.envs import libero_env

        return libero_env.task_names(suite)
    raise unknown_suite(suite)


def make_expert(env: SimEnv):
    """The scripted expert for env's task: callable obs -> action [action_dim], with reset()."""
    from vista_exp.envs import metaworld_env

    if isinstance(env, metaworld_env.MetaWorldEnv):
        return metaworld_env.MetaWorldExpert(env)
    from vista_exp.envs import libero_planner

    return libero_planner.make_libero_expert(env)


__all__ = ["SimEnv", "make_env", "make_expert", "task_names", "LIBERO_SUITES"]
