"""Simulator adapters behind one interface (base.SimEnv) and their scripted experts.

A config names its simulator by the adapter's class path: data.env (demonstrations, training's task list) and
eval.env (evaluation). A new simulator is a SimEnv subclass plus the data and eval files that name it; nothing
here lists the adapters."""

from __future__ import annotations

from vista_exp.envs.base import SimEnv
from vista_exp.errors import VistaError

# the adapters this package ships (the class paths conf/data/*.yaml and conf/eval/*.yaml name)
METAWORLD = "vista_exp.envs.metaworld_env.MetaWorldEnv"
LIBERO = "vista_exp.envs.libero_env.LiberoEnv"


def env_class(path: str) -> type[SimEnv]:
    """The adapter class a config names (its action_dim, suites and step limits are class attributes: no
    simulator is started)."""
    from vista_exp.plugins import located, subclass_of

    return located(path, "env", "a simulator adapter (a SimEnv subclass)", METAWORLD, subclass_of(SimEnv))


def make_env(env: str, suite: str, task: str | int, image_size: int = 128, **kw) -> SimEnv:
    """An environment of adapter `env` for `task` of `suite` (a name, or its index in the suite as LIBERO numbers
    them) rendering [image_size, image_size, 3] images; kw: the adapter's own options."""
    return env_class(env)(suite, resolve_tasks(env, suite, [task])[0], image_size=image_size, **kw)


def task_names(env: str, suite: str) -> list[str]:
    return env_class(env).task_names(suite)


def task_name(names: list[str], task) -> str | None:
    """A task given by name or by its index in the suite -> its name; None if the suite has no such task."""
    if (isinstance(task, int) and not isinstance(task, bool)) or str(task).isdigit():
        return names[int(task)] if 0 <= int(task) < len(names) else None
    return task if task in names else None


def resolve_tasks(env: str, suite: str, tasks) -> list[str]:
    """`tasks` (None or empty = every task of the suite) as names, checked against the suite's tasks.
    Each entry is a task name or the task's index in the suite (LIBERO's task ids: `data.tasks=[0,3]`)."""
    names = task_names(env, suite)
    given = list(tasks) if tasks else names
    chosen = [task_name(names, t) for t in given]
    unknown = [str(t) for t, name in zip(given, chosen) if name is None]
    if unknown:
        raise VistaError(
            f"unknown task(s) {unknown} for {suite}",
            f"use task names or ids 0..{len(names) - 1} of the suite: " + ", ".join(f"{i} {n}" for i, n in enumerate(names)),
        )
    return chosen


__all__ = ["LIBERO", "METAWORLD", "SimEnv", "env_class", "make_env", "resolve_tasks", "task_names"]
