"""User-facing errors: one message that names the problem and the fix."""

from __future__ import annotations

import errno
import functools
import os
import re
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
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


class DiskFull(VistaError):
    """A write failed for want of space. What finished stays (it is the resume point); only the cut file goes.
    keeps_output: the job folder holds a resume point (a checkpoint), so the command leaves it in place."""

    keeps_output = False


# a full disk (ENOSPC), a user's quota (EDQUOT) or the file-size limit (EFBIG, `ulimit -f`): one remedy
FULL = {
    errno.ENOSPC: "no space left on the device",
    errno.EDQUOT: "the disk quota is used up",
    errno.EFBIG: "the file-size limit was reached",
}
# native writers carry the errno only in their text: HDF5's RuntimeError ("errno = 28"), safetensors' Rust
# error ("os error 28")
_TEXT_ERRNO = re.compile(r"(?:errno = |os error )(\d+)")


def _chain(err: BaseException | None) -> Iterator[BaseException]:
    """`err` and its causes / contexts, each once."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        yield err
        err = err.__cause__ or err.__context__


def full_disk_errno(err: BaseException) -> int | None:
    """The ENOSPC / EDQUOT / EFBIG behind `err` or anything in its chain, else None."""
    for e in _chain(err):
        code = e.errno if isinstance(e, OSError) else None
        if code is None and (found := _TEXT_ERRNO.search(str(e))):
            code = int(found.group(1))
        if code in FULL:
            return code
    return None


def full_disk_error(err: BaseException, path: str | os.PathLike | None = None, written: int | None = None) -> DiskFull | None:
    """One message for a write that failed for want of space (None when `err` is another failure): the file,
    how far it got, what is free there, and the remedy."""
    code = full_disk_errno(err)
    if code is None:
        return None
    path = path or next((e.filename for e in _chain(err) if isinstance(e, OSError) and e.filename), None)
    where = f"while writing '{path}'" if path else "while writing its output"
    got = f" ({human_bytes(written)} of it were written)" if written else ""
    again = "run the same command again: what finished is kept, the cut file was removed"
    if code == errno.EFBIG:
        import resource

        limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        shown = "unlimited" if limit == resource.RLIM_INFINITY else human_bytes(limit)
        return DiskFull(f"{FULL[code]} ({shown}) {where}{got}", f"raise the limit (ulimit -f unlimited) and {again}")
    folder = next((p for p in (Path(path), *Path(path).parents) if p.is_dir()), None) if path else None
    free = f"; {human_bytes(shutil.disk_usage(folder).free)} are free there" if folder else ""
    need = f"more than {human_bytes(written)}" if written else "space"
    return DiskFull(f"{FULL[code]} {where}{got}{free}", f"free {need} on that filesystem (or write to a larger disk) and {again}")


# a folder the command may not write: the filesystem's answer, and what to do
REFUSED = {
    errno.EROFS: ("is on a read-only filesystem", "write to a folder on a writable filesystem"),
    errno.EACCES: ("may not be written by this user (permission denied)", "write to a folder you own, or ask its owner for write access"),
    errno.EPERM: ("may not be written by this user (operation not permitted)", "write to a folder you own"),
}


def unwritable_error(err: BaseException) -> VistaError | None:
    """One message for a write the filesystem refused (read-only, no permission), else None."""
    refused = next((e for e in _chain(err) if isinstance(e, OSError) and e.errno in REFUSED and e.filename), None)
    if refused is None:
        return None
    what, fix = REFUSED[refused.errno]
    return VistaError(f"'{refused.filename}' {what}", f"{fix}; nothing else was changed")


def environment_error(err: BaseException) -> VistaError | None:
    """The user-facing message for a failure of the machine rather than of the code (a full disk, a folder that
    cannot be written), or None."""
    return full_disk_error(err) or unwritable_error(err)


def human_bytes(n: float) -> str:
    """1536 -> '1.5 KiB'."""
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if abs(n) < 1024:
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def exit_on_user_error(fn: F) -> F:
    """Turn a VistaError raised by a command (or a write that ran out of space) into one line on stderr and
    exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except VistaError as err:
            exit_with(err)
        except Exception as err:
            machine = environment_error(err)
            if machine is None:
                raise
            exit_with(machine)

    return wrapper  # type: ignore[return-value]


def exit_with(err: VistaError) -> NoReturn:
    """The one message on stderr, exit code 2."""
    print(f"error: {err}", file=sys.stderr)
    sys.exit(2)
