"""A lock that works across the nodes of a cluster, for artifacts and track stores on shared filesystems.

fcntl/flock locks are not reliable on NFS, Lustre or BeeGFS (some refuse them with ENOSYS, some grant them
to two nodes at once). filelock's SoftFileLease needs only an atomic exclusive create: the holder writes a
marker (pid, host, a token) and refreshes it from a heartbeat thread; a contender takes the lock when the
holder's process is gone (same host) or the marker has not been refreshed for `lease_duration` seconds (a
killed or frozen holder on another node). Beside it, `<lock>.owner.json` names the job that holds it, so a
waiting job can say whom it waits for.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from vista_exp.errors import VistaError
from vista_exp.fileio import write_json

LEASE_SECONDS = 60.0  # a holder silent this long (killed, frozen, node lost) loses the lock
HEARTBEAT_SECONDS = 10.0  # how often the holder refreshes its claim
REPORT_EVERY = 300.0  # how often a waiting job repeats whom it waits for


def job_label() -> str:
    """What identifies this process to a person reading the owner file."""
    for key in ("SLURM_JOB_ID", "TORCHELASTIC_RUN_ID", "PBS_JOBID", "LSB_JOBID"):
        if key in os.environ:
            return f"{key}={os.environ[key]}"
    return "local"


def holder(path: Path) -> str:
    """Who holds the lock at `path`, in words (from the owner file, else from filelock's marker)."""
    owner = path.with_name(path.name + ".owner.json")
    with contextlib.suppress(OSError, ValueError):
        info = json.loads(owner.read_text())
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info["since"]))
        return f"pid {info['pid']} on {info['host']} ({info['job']}, since {since})"
    with contextlib.suppress(OSError):
        fields = dict(line.split("=", 1) for line in path.read_text().splitlines() if "=" in line)
        return f"pid {fields.get('pid', '?')} on {fields.get('host', '?')}"
    return "a process that has just released it"


@contextlib.contextmanager
def shared_lock(path: str | os.PathLike, timeout: float, what: str) -> Iterator[None]:
    """Hold the lock at `path` (its folder is created) for the block; wait up to `timeout` seconds for it.
    what: the thing the lock guards, for the messages ("the artifact stage0-sft-1a2b3c")."""
    from filelock import SoftFileLease, Timeout

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lease = SoftFileLease(str(path), lease_duration=LEASE_SECONDS, heartbeat_interval=HEARTBEAT_SECONDS)
    start, first = time.monotonic(), True
    while True:
        waited = time.monotonic() - start
        try:
            # the first try does not wait, so a job that has to wait says so at once
            lease.acquire(timeout=0 if first else min(REPORT_EVERY, max(0.0, timeout - waited)), poll_interval=0.5)
            break
        except Timeout:
            if waited >= timeout:
                raise VistaError(
                    f"waited {waited:.0f} s for {what}: the lock {path} is held by {holder(path)}",
                    "wait for that job to finish, or stop it; a killed holder's lock is taken over "
                    f"{LEASE_SECONDS:.0f} s after its last heartbeat",
                ) from None
            print(f"waiting for {what}: the lock is held by {holder(path)}", flush=True)
        except OSError as err:
            fix = (
                "put the artifact store (pipeline.artifacts) on a filesystem that supports exclusive file creation"
                if err.errno in (errno.ENOSYS, errno.EOPNOTSUPP, errno.EROFS)
                else "check that the folder is writable"
            )
            raise VistaError(f"cannot lock {path}: {err.strerror or err}", fix) from None
        first = False
    owner = path.with_name(path.name + ".owner.json")
    try:
        write_json(owner, {"pid": os.getpid(), "host": socket.gethostname(), "job": job_label(), "since": time.time()})
        yield
    finally:
        owner.unlink(missing_ok=True)
        lease.release()
