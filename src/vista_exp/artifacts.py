"""A content-addressed artifact store: one folder per artifact, named by the hash of everything that decides
its content, built once and reused after.

An artifact is built under a lock that holds on shared filesystems (locks.py), so a parallel job that needs
the same one waits instead of building it twice. It is built into a hidden staging folder named by the same
hash, which keeps a cut build's resume point (a mid-stage checkpoint) for the next run; its completion
marker is written last, and the folder is then renamed into place: a folder without the marker is never an
artifact. An artifact built in place (an evaluation, whose episodes file is its own resume point) only gets
the marker. With several processes per job, rank 0 alone locks, decides and writes; the other ranks follow
its decision through the job's rank channel (distributed.RankChannel) and wait for the marker.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

from vista_exp.distributed import RankChannel
from vista_exp.fileio import remove_path
from vista_exp.locks import shared_lock

MARKER = "COMPLETE"


def record_hash(record: dict) -> str:
    """The hash that names an artifact: of its record (everything that decides its content), as sorted JSON."""
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()


def is_complete(folder: Path) -> bool:
    return (folder / MARKER).exists()


def staging_folder(folder: Path) -> Path:
    """Where the artifact `folder` is built (hidden, named by the same hash): it keeps a cut build's resume
    point, so the next run of the same settings resumes it; renamed onto `folder` when complete."""
    return folder.with_name(f".{folder.name}.staging")


class ArtifactStore:
    def __init__(self, root: str | os.PathLike, lock_timeout: float):
        """lock_timeout: how long (s) a job waits for another one building the same artifact."""
        self.root, self.lock_timeout = Path(root), float(lock_timeout)

    def ensure(
        self,
        name: str,
        digest: str,
        build: Callable[[Path], None],
        what: str,
        staged: bool = True,
        may_build: Callable[[], None] | None = None,
        ranks: RankChannel | None = None,
        key: str = "",
        follow: Callable[[Path], None] | None = None,
    ) -> tuple[Path, bool]:
        """(the artifact's folder, whether this run built it). Reused when complete; else built under the lock.

        build(folder): fills the staging folder (staged) or the artifact's own folder (in place). may_build():
        raises when this run may not build (it is called under the lock, once the artifact is known missing).
        ranks/key/follow: in a multi-process job rank 0 decides "build" or "reuse" under `key`; a rank > 0
        reuses, or runs follow(staging) alongside rank 0's build and waits for the marker."""
        folder = self.root / name
        staging = staging_folder(folder) if staged else folder
        if ranks is not None and not ranks.is_zero:
            if ranks.decision(key)["action"] == "reuse":
                return folder, False
            follow(staging)
            ranks.wait_for(lambda: is_complete(folder), f"{what} {name}")
            return folder, True
        if is_complete(folder):
            self._decide(ranks, key, "reuse")
            return folder, False
        with shared_lock(self.root / f".{name}.lock", self.lock_timeout, f"the {what} {name}"):
            if is_complete(folder):  # another job finished it while this one waited
                self._decide(ranks, key, "reuse")
                return folder, False
            if may_build is not None:
                may_build()
            for stale in self.root.glob(f".{name}.*.tmp"):  # a killed build's leftovers (the lock is ours)
                shutil.rmtree(stale, ignore_errors=True)
            self._decide(ranks, key, "build")
            build(staging)
            (staging / MARKER).write_text(digest + "\n")  # written last: a folder without it is not an artifact
            if staged:
                if folder.exists():  # an unfinished folder left by another version
                    remove_path(folder)
                os.replace(staging, folder)
            return folder, True

    @staticmethod
    def _decide(ranks: RankChannel | None, key: str, action: str) -> None:
        if ranks is not None:
            ranks.decide(key, {"action": action})

    def count(self, prefix: str) -> dict[str, int]:
        """Complete artifacts whose names start with `prefix`, by their name's first part (e.g. stage0)."""
        counts: dict[str, int] = {}
        for folder in self.root.iterdir():
            if folder.is_dir() and is_complete(folder) and folder.name.startswith(prefix):
                first = folder.name.split("-", 1)[0]
                counts[first] = counts.get(first, 0) + 1
        return counts
