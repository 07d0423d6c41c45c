"""Worker pools that end: a worker's error or death stops the command at once, with the worker's message.

vista-demos, vista-annotate and evaluation fan jobs out to spawned processes (fresh interpreters: GL
contexts and h5py handles must not cross fork()). concurrent.futures' ProcessPoolExecutor is used rather
than multiprocessing.Pool because it notices a worker that dies (BrokenProcessPool) instead of waiting
for its result forever. On any failure the other workers are stopped, and the temporary files that the
workers left half-written (fileio.atomic_path's hidden `.NAME.*.tmp`) are removed. A worker whose parent
is gone (killed with SIGKILL, which no handler sees) exits within a second: the executor's queues would
otherwise keep it waiting for work forever, holding the command's terminal or pipe open.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import TypeVar

from vista_exp.errors import VistaError
from vista_exp.fileio import remove_path

J = TypeVar("J")
R = TypeVar("R")

TEMP_GLOB = ".*.tmp"  # what fileio.atomic_path names its temporaries
POLL_SECONDS = 0.5  # how often the parent checks that no worker has died
ORPHAN_POLL_SECONDS = 1.0  # how often a worker checks that its parent is alive
SIGTERM_EXIT = 143  # 128 + SIGTERM, what a shell reports for a job ended by SIGTERM


@contextlib.contextmanager
def main_module_hidden() -> Iterator[None]:
    """Start spawned processes inside this block without re-importing the command's __main__ module.

    A spawned child first imports the parent's __main__ (multiprocessing's main-module fixup); for vista-run
    or vista-eval that is torch, Lightning and transformers, several seconds per child. Simulator processes
    need none of it (their factories are importable by name), so this hides __main__'s file while they start:
    8 Meta-World simulators started in 20 s under a vista-run-like __main__, in 4 s without it."""
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    saved, spec = main.__dict__.pop("__file__", None), getattr(main, "__spec__", None)
    main.__spec__ = None  # a module run with -m is re-imported by name instead
    try:
        yield
    finally:
        main.__spec__ = spec
        if saved is not None:
            main.__file__ = saved


class Terminated(KeyboardInterrupt):
    """SIGTERM received inside `sigterm_interrupts`: unwinds like Ctrl-C, so cleanup runs; commands exit 143."""


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """Inside this block SIGTERM raises Terminated in the main thread instead of ending the process at once, so
    `finally` blocks run: an evaluation terminates its simulator processes, which would otherwise find their pipe
    gone and each print gymnasium's traceback. A handler someone else installed (Lightning's, a launcher's) is kept."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def terminated(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def exit_when_orphaned(parent: int) -> None:
    """A worker's initializer: a daemon thread ends the worker once its parent process is gone. A worker's
    copy of the executor's call queue holds both ends of its pipe, so a dead parent never reads as EOF."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(ORPHAN_POLL_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="orphan-watch", daemon=True).start()


def temp_files(folders: Iterable[str | Path]) -> set[Path]:
    """The hidden temporaries of atomic writes under `folders` (recursively)."""
    found: set[Path] = set()
    for folder in folders:
        folder = Path(folder)
        if folder.is_dir():
            found.update(folder.rglob(TEMP_GLOB))
    return found


def exit_description(exitcode: int | None) -> str:
    """'killed by signal SIGSEGV' / 'exit code 3' for a process's exitcode."""
    if exitcode is None:
        return "still running"
    if exitcode < 0:
        try:
            return f"killed by signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


def dead_workers(processes: dict, grace: float = 2.0) -> str:
    """What ended the worker(s) that broke the pool. A dying worker can close its pipe a moment before its exit
    status exists, so this waits up to `grace` seconds for one; the executor itself sends SIGTERM to the other
    workers, so an exit by another cause names the one that died, and only failing that is every abnormal exit
    listed."""
    procs = list(processes.values())
    culprits = [c for _, c in abnormal_exits(procs, grace, ignore=(None, 0, -signal.SIGTERM))]
    culprits = culprits or [c for _, c in abnormal_exits(procs, 0.0)]
    return ", ".join(sorted({exit_description(c) for c in culprits})) or "its exit status is unknown"


def abnormal_exits(processes: list, grace: float = 2.0, ignore: tuple = (None, 0)) -> list[tuple[int, int]]:
    """(index, exit code) of the processes whose exit code is not in `ignore` (None: still running), waiting up
    to `grace` seconds for at least one: a process that died can close its pipe before its exit status exists."""
    deadline = time.monotonic() + grace
    while True:
        found = [(i, p.exitcode) for i, p in enumerate(processes) if p.exitcode not in ignore]
        if found or time.monotonic() >= deadline:
            return found
        time.sleep(0.05)


def stop_workers(processes: dict, grace: float = 2.0) -> None:
    """SIGTERM every live worker, then SIGKILL those still alive after `grace` seconds (a worker may have
    inherited an ignored SIGTERM, or be stuck in native code)."""
    alive = [p for p in list(processes.values()) if p.exitcode is None]
    for p in alive:
        p.terminate()
    deadline = time.monotonic() + grace
    for p in alive:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.exitcode is None:
            p.kill()
            p.join(grace)


def worker_died(processes: dict, what: str) -> VistaError:
    """The error for a pool whose worker died; the other workers are stopped first."""
    died = dead_workers(processes)
    stop_workers(processes)
    return VistaError(
        f"a worker process died ({died}) while running a {what}",
        "the worker's own output above may say why (out of memory, a full disk, a file-size limit, a crash "
        "in a native library); fix that and re-run: finished work is kept",
    )


def map_in_workers(fn: Callable[[J], R], jobs: list[J], workers: int, what: str, temp_dirs: Iterable[str | Path] = ()) -> Iterator[R]:
    """Yield fn(job) for every job, in completion order, from `workers` spawned processes.

    workers <= 1 runs the jobs in this process, one after the other. `what` names a job in messages
    ("demonstration block"). `temp_dirs`: folders the workers write into atomically; temporaries that
    appeared there during the run are removed if it fails. An exception raised by fn propagates as
    itself (a VistaError keeps its message and fix); a worker killed by a signal becomes a VistaError
    naming the signal.
    """
    temp_dirs = [Path(d) for d in temp_dirs]
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            yield fn(job)
        return
    before = temp_files(temp_dirs)
    executor = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"), initializer=exit_when_orphaned, initargs=(os.getpid(),)
    )
    # the executor's own pid -> Process table, filled as workers start: their exit codes say how one died
    processes = executor._processes
    ok = False
    try:
        pending = {executor.submit(fn, job) for job in jobs}
        while pending:
            # a timeout, to look at the workers ourselves: the executor can miss a death for as long as another
            # worker's job runs (it waits on the process sentinels it knew when it last woke)
            done, pending = wait(pending, timeout=POLL_SECONDS, return_when=FIRST_COMPLETED)
            if not done and any(p.exitcode not in (None, 0) for p in list(processes.values())):
                raise worker_died(processes, what)
            for future in done:
                try:
                    result = future.result()
                except BrokenProcessPool:
                    raise worker_died(processes, what) from None
                yield result
        ok = True
    finally:
        if not ok:
            stop_workers(processes)  # now, rather than let the other workers finish their jobs (an evaluation job takes minutes)
        executor.shutdown(wait=True, cancel_futures=True)
        if not ok:
            for path in temp_files(temp_dirs) - before:
                remove_path(path)
