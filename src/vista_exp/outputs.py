"""A failed command removes what it created and nothing else.

`Snapshot` records, before a command writes anything, which part of a path already existed: the highest
missing ancestor, and the entries (two levels deep) of an existing folder. `undo` then removes only what
appeared since: a folder this command created (with the empty ancestors it created on the way), or, in a
folder that was already there, the entries that are new. A folder the user had is never removed.

Hydra creates a job's output folder before the task runs, so the snapshot of that folder is taken by a
Hydra callback (`OutputGuard`, in every command's `hydra.callbacks`) at run or multirun start, before
Hydra's mkdir. The callback travels to the job (it is part of the pickled Hydra context under launchers
that run jobs elsewhere) and hands the snapshot over in `on_job_start`.

A folder a command writes into and resumes (a store, a track store, an import's `.OUT.partial`) is claimed
by its meta.json (`claim_folder`): a folder without it is the user's, and is refused, never filled.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, remove_path, write_json

DEPTH = 2  # levels of an existing folder recorded: a sweep folder's job folders and their entries


def _entries(root: Path, depth: int) -> frozenset[str]:
    found, level = [], [root]
    for _ in range(depth):
        nxt = []
        for folder in level:
            with os.scandir(folder) as it:
                for entry in it:
                    found.append(Path(entry.path).relative_to(root).as_posix())
                    if entry.is_dir(follow_symlinks=False):
                        nxt.append(Path(entry.path))
        level = nxt
    return frozenset(found)


@dataclass(frozen=True)
class Snapshot:
    root: Path  # absolute
    first_new: Path | None  # the highest ancestor of root (or root itself) that did not exist; None if root existed
    entries: frozenset[str]  # relative paths under root, DEPTH levels deep, when root existed

    @classmethod
    def take(cls, root: str | os.PathLike) -> Snapshot:
        root = Path(os.path.abspath(root))
        if root.exists():
            return cls(root, None, _entries(root, DEPTH) if root.is_dir() else frozenset())
        first_new = root
        while not first_new.parent.exists():
            first_new = first_new.parent
        return cls(root, first_new, frozenset())

    def created(self, path: Path) -> bool:
        """Whether `path` (absolute) did not exist at the snapshot, as far as it recorded: paths deeper than
        DEPTH under an existing root count as existing, so they are never removed."""
        if self.first_new is not None:
            return path == self.first_new or self.first_new in path.parents
        if path == self.root or self.root not in path.parents:
            return False
        rel = path.relative_to(self.root)
        return len(rel.parts) <= DEPTH and rel.as_posix() not in self.entries

    @contextlib.contextmanager
    def undone_unless(self, kept: Callable[[], bool]) -> Iterator[None]:
        """Around filling an output this command created: if the filling fails before kept() (any finished
        part written), what appeared since the snapshot goes; finished parts stay for a re-run to resume from."""
        try:
            yield
        except BaseException:
            if not kept():
                self.undo()
            raise

    def undo(self, rel: str = "") -> list[Path]:
        """Remove what appeared at root/rel since the snapshot; returns what was removed."""
        target = self.root / rel
        if not target.exists():
            removed = []
        elif self.created(target):
            remove_path(target)
            removed = [target]
        else:  # it was there: remove only its new entries
            removed = [entry for entry in sorted(target.iterdir()) if self.created(entry)] if target.is_dir() else []
            for entry in removed:
                remove_path(entry)
            return removed
        self.remove_new_ancestors(target.parent)
        return removed

    def remove_new_ancestors(self, folder: Path) -> None:
        """Remove `folder` and its parents while they are empty and were created after the snapshot."""
        while self.created(folder):
            try:
                folder.rmdir()
            except OSError:  # not empty (another job's output) or already gone
                return
            folder = folder.parent


def require_writable(folder: str, key: str) -> str:
    """`folder`, if this process can create or write it; else one message and exit 2, before Hydra's own mkdir
    would end in its traceback (a read-only filesystem refuses even root)."""

    from vista_exp.errors import exit_with

    existing = Path(os.path.abspath(folder))
    while not existing.exists():
        existing = existing.parent
    if not os.access(existing, os.W_OK):
        exit_with(
            VistaError(
                f"{key}={folder}: '{existing}' cannot be written (a read-only filesystem, or no permission)",
                f"set {key} to a writable folder",
            )
        )
    return folder


# The snapshot of the current Hydra job's output folder (set by OutputGuard.on_job_start).
_current: tuple[Snapshot, str, bool] | None = None  # (snapshot, job folder relative to its root, multirun)


class OutputGuard(Callback):
    """Hydra callback: snapshot the run folder (or the sweep folder) before Hydra creates it."""

    def __init__(self) -> None:
        self.snapshot: Snapshot | None = None
        self.multirun = False

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        self.snapshot, self.multirun = Snapshot.take(require_writable(str(config.hydra.run.dir), "hydra.run.dir")), False

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        self.snapshot, self.multirun = Snapshot.take(require_writable(str(config.hydra.sweep.dir), "hydra.sweep.dir")), True

    def on_job_start(self, config: DictConfig, **kwargs) -> None:
        global _current
        if self.snapshot is None:
            _current = None
            return
        job = Path(str(config.hydra.runtime.output_dir))
        try:
            rel = job.relative_to(self.snapshot.root).as_posix()
        except ValueError:  # resolved to another folder than the one recorded: remove nothing
            _current = None
            return
        _current = (self.snapshot, rel, self.multirun)


def discard_job_output() -> list[Path]:
    """After a user error: remove what this job created in its output folder (nothing it did not create)."""
    global _current
    if _current is None:
        return []
    snapshot, rel, multirun = _current
    _current = None
    removed = snapshot.undo(rel)
    if multirun and snapshot.first_new is not None:
        # the sweep folder is this command's: once it holds only Hydra's multirun.yaml, it goes too
        left = {p.name for p in snapshot.root.iterdir()} if snapshot.root.is_dir() else set()
        if left <= {"multirun.yaml"}:
            (snapshot.root / "multirun.yaml").unlink(missing_ok=True)
            snapshot.root.rmdir()
            removed.append(snapshot.root)
            snapshot.remove_new_ancestors(snapshot.root.parent)
    return removed


def not_ours(root: Path, what: str) -> VistaError:
    return VistaError(
        f"'{root}' holds files but not the meta.json this project writes into {what}: it is someone else's folder",
        f"name a new or empty folder; '{root}' is left as it is",
    )


def claim_folder(root: Path, meta: dict, what: str) -> None:
    """Make `root` ours by writing its meta.json (the marker every writer of ours checks on a re-run). A folder
    that does not exist appears with its marker in place (built beside it, then renamed), so a folder of that
    name without the marker is never ours; an empty folder the user made is used; one with files is refused."""
    if root.exists():
        if not root.is_dir() or any(root.iterdir()):
            raise not_ours(root, what)
        write_json(root / "meta.json", meta)
        return
    with atomic_path(root, is_dir=True) as tmp:
        write_json(tmp / "meta.json", meta)
