"""User-facing errors: one message that names the problem and the fix."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import NoReturn, TypeVar

F = TypeVar("F", bound=Callable)


class VistaError(Exception):
    """A problem with the user's input (data, config, paths), not a bug.

    The message must say what is wrong and how to fix it.
    """

    def __init__(self, problem: str | VistaError, fix: str | None = None):
        if isinstance(problem, VistaError):  # rebuilt from the instance itself (gymnasium's AsyncVectorEnv re-raises so)
            problem, fix = problem.problem, problem.fix
        if fix is None:
            raise TypeError("a VistaError names the problem and the fix")
        self.problem = problem
        self.fix = fix
        super().__init__(f"{problem}\n  fix: {fix}")

    def __reduce__(self):
        # pickle by (problem, fix): the default would call __init__ with the one formatted message, so an error
        # raised in a worker process could not be rebuilt in the parent (and a multiprocessing pool would hang)
        return type(self), (self.problem, self.fix)


def exit_on_user_error(fn: F) -> F:
    """Turn a VistaError raised by a command into one line on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except VistaError as err:
            exit_with(err)

    return wrapper  # type: ignore[return-value]


def exit_with(err: VistaError) -> NoReturn:
    """The one message on stderr, exit code 2."""
    print(f"error: {err}", file=sys.stderr)
    sys.exit(2)
