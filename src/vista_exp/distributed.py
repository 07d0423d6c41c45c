"""How one job spreads over devices: the world size, this process's rank, and the per-device batch.

Every batch size in the configs is the global batch, as the paper states it (Stage 0: 128 over 8 A100s).
`plan_batch` derives what one device computes per forward pass and how many passes are accumulated per
optimizer step:

    global batch = world size x per-device batch x accumulation

Lightning launches the processes (its `ddp` strategy re-runs the command for ranks 1..N-1 with LOCAL_RANK
set; SLURM/submitit or torchrun start them all with RANK / SLURM_PROCID); this module only reads where a
process stands.
"""

from __future__ import annotations

import contextlib
import os
import socket
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from omegaconf import DictConfig

from vista_exp.errors import VistaError
from vista_exp.fileio import peek_json, write_json


@dataclass(frozen=True)
class BatchPlan:
    """One optimizer step: `global_batch` samples = `world` devices x `accumulation` passes x `per_device`."""

    global_batch: int
    world: int
    per_device: int
    accumulation: int

    def record(self) -> dict:
        return asdict(self)


def devices_per_node(trainer: DictConfig) -> int:
    """trainer.devices as a count (an int, a list of device ids, or auto/-1 = every visible device)."""
    devices = trainer.devices
    if isinstance(devices, str) and devices.isdigit():
        devices = int(devices)
    if devices in ("auto", -1):
        import torch

        gpu = str(trainer.accelerator) in ("gpu", "cuda", "auto") and torch.cuda.is_available()
        return torch.cuda.device_count() if gpu else 1  # without a GPU, Lightning's auto is one CPU process
    if isinstance(devices, int):
        if devices < 1:
            raise VistaError(f"trainer.devices={devices} is not a device count", "set trainer.devices to 1 or more (or auto)")
        return devices
    try:
        return len(list(devices))
    except TypeError:
        raise VistaError(
            f"trainer.devices={devices!r} is neither a count nor a list of device ids", "set trainer.devices=2 or trainer.devices=[0,1]"
        ) from None


def world_size(trainer: DictConfig) -> int:
    nodes = int(trainer.get("num_nodes") or 1)
    if nodes < 1:
        raise VistaError(f"trainer.num_nodes={nodes} is not a node count", "set trainer.num_nodes to 1 or more")
    return devices_per_node(trainer) * nodes


def plan_batch(
    global_batch: int, world: int, max_per_device: int | None = None, even: bool = False, what: str = "data.batch_size"
) -> BatchPlan:
    """Split a global batch over `world` devices, accumulating as few passes as keep each pass within
    `max_per_device`. even: every per-device batch must be even (Stage 1's in-batch pairs (b, b^1) then
    never straddle two devices or two passes)."""
    global_batch = int(global_batch)
    if global_batch < 1:
        raise VistaError(f"{what}={global_batch} is not a batch size", f"set {what} to a positive global batch")
    if global_batch % world:
        fits = [b for b in (global_batch - global_batch % world, global_batch - global_batch % world + world) if b > 0]
        raise VistaError(
            f"the global batch {what}={global_batch} does not divide over {world} devices",
            f"use a multiple of {world} (e.g. {' or '.join(map(str, fits))}) or change trainer.devices / trainer.num_nodes",
        )
    per_rank = global_batch // world
    cap = int(max_per_device) if max_per_device else per_rank
    if cap < 1:
        raise VistaError(f"data.max_per_device_batch={max_per_device} is not a batch size", "set it to 1 or more, or null")
    for accumulation in range(1, per_rank + 1):
        per_device = per_rank // accumulation
        if per_rank % accumulation or per_device > cap or (even and per_device % 2):
            continue
        return BatchPlan(global_batch, world, per_device, accumulation)
    need = "an even per-device batch" if even else "a per-device batch"
    raise VistaError(
        f"the global batch {what}={global_batch} over {world} devices gives {per_rank} samples per device, "
        f"which cannot be split into passes of {need} of at most {cap}",
        f"use a global batch that is a multiple of {2 * world if even else world} x a batch that fits, or raise data.max_per_device_batch",
    )


def rank_from_env(per_node: int = 1) -> int:
    """This process's global rank: torchrun's RANK, SLURM's SLURM_PROCID (one task per device), or Lightning's
    own launcher (NODE_RANK x devices per node + LOCAL_RANK); 0 for a single process."""
    if "RANK" in os.environ:
        return int(os.environ["RANK"])
    if int(os.environ.get("SLURM_NTASKS", "1")) > 1 and "SLURM_PROCID" in os.environ:
        return int(os.environ["SLURM_PROCID"])
    return int(os.environ.get("NODE_RANK", "0")) * per_node + int(os.environ.get("LOCAL_RANK", "0"))


def launched_externally() -> bool:
    """True when every rank of this job was started by a cluster launcher (SLURM tasks, torchrun), not by
    Lightning re-running the command."""
    return "TORCHELASTIC_RUN_ID" in os.environ or int(os.environ.get("SLURM_NTASKS", "1")) > 1


def job_run_id() -> str:
    """An id shared by every rank of this run of the job (and different at a requeue), used to name the
    files through which rank 0 tells the others what it decided."""
    if "VISTA_RUN_ID" in os.environ:
        return os.environ["VISTA_RUN_ID"]
    if "TORCHELASTIC_RUN_ID" in os.environ:
        return f"elastic-{os.environ['TORCHELASTIC_RUN_ID']}-{os.environ.get('TORCHELASTIC_RESTART_COUNT', '0')}"
    if "SLURM_JOB_ID" in os.environ:
        return f"slurm-{os.environ['SLURM_JOB_ID']}-{os.environ.get('SLURM_RESTART_COUNT', '0')}"
    return "local"


class RankChannel:
    """How rank 0 of a multi-process job tells the other ranks what it decided, through files in the job folder.

    Every rank runs the same command. Rank 0 alone takes the artifact lock and decides, per stage, "build"
    or "reuse"; it writes the decision to <job>/.ranks/<run id>/<stage>.json before training, and the other
    ranks read it (they would otherwise race the lock against rank 0 and deadlock, or decide differently).
    After a training the other ranks wait for the artifact's completion marker, which rank 0 writes last
    (the barrier before they read its weights). If rank 0 fails it leaves abort.json, and the others stop."""

    POLL = 0.5  # s between looks at the folder

    def __init__(self, job: Path, rank: int, world: int, timeout: float):
        self.folder = Path(job) / ".ranks" / job_run_id()
        self.rank, self.world, self.timeout = int(rank), int(world), float(timeout)
        self._saw_rank0 = False  # a folder that disappears after rank 0 was seen means rank 0 is gone
        self.trained = False  # rank 0 decided to train a stage (the ranks Lightning starts then exist)
        if self.rank == 0:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_json(self.folder / "rank0.json", {"pid": os.getpid(), "host": socket.gethostname()})

    @property
    def is_zero(self) -> bool:
        return self.rank == 0

    def decide(self, key: str, decision: dict) -> None:
        self.trained = self.trained or decision.get("action") == "build"
        write_json(self.folder / f"{key}.json", decision)

    def abort(self, reason: str) -> None:
        write_json(self.folder / "abort.json", {"reason": reason})

    def done(self) -> None:
        """A rank other than 0 has read every decision it needs, or has stopped."""
        write_json(self.folder / f"done-rank{self.rank}.json", {"pid": os.getpid()})

    def close(self, others_started: bool, wait: float = 60.0) -> None:
        """Rank 0: remove the folder once every other rank is done with it. others_started: whether the other
        ranks exist (launched externally, or started by a Lightning fit on rank 0); without them there is no
        one to wait for."""
        from vista_exp.fileio import remove_path

        start = time.monotonic()
        while others_started and not all((self.folder / f"done-rank{r}.json").exists() for r in range(1, self.world)):
            if time.monotonic() - start > wait:
                return  # a rank that never reads them leaves a few bytes behind, not a hang
            time.sleep(self.POLL)
        remove_path(self.folder)
        with contextlib.suppress(OSError):
            self.folder.parent.rmdir()  # only if no other run's folder is left

    def _check_rank0(self) -> None:
        reason = (peek_json(self.folder / "abort.json") or {}).get("reason")
        if reason is not None:
            raise VistaError(f"rank 0 stopped: {reason}", "see rank 0's message above")
        if not (self.folder / "rank0.json").exists():
            if self._saw_rank0:  # rank 0 removed the folder: it failed (the output guard tidies up), or it ended
                raise VistaError("rank 0 stopped and removed its decisions", "see rank 0's message above")
            return  # rank 0 has not started yet (ranks launched together by SLURM or torchrun)
        self._saw_rank0 = True
        zero = peek_json(self.folder / "rank0.json")
        with contextlib.suppress(ValueError, KeyError, TypeError):
            if zero["host"] == socket.gethostname():
                try:
                    os.kill(int(zero["pid"]), 0)
                except ProcessLookupError:
                    raise VistaError(f"rank 0 (pid {zero['pid']}) exited without a decision", "see rank 0's message above") from None
                except PermissionError:
                    pass

    def wait_for(self, ready, what: str):
        """Poll until ready() returns something truthy (returned); rank 0's failure or the timeout is an error."""
        start = time.monotonic()
        while not (value := ready()):
            self._check_rank0()
            if time.monotonic() - start > self.timeout:
                raise VistaError(
                    f"rank {self.rank} waited {self.timeout:.0f} s for rank 0's {what}",
                    "check rank 0's log; raise pipeline.lock_timeout if its stage is that long",
                )
            time.sleep(self.POLL)
        return value

    def decision(self, key: str) -> dict:
        path = self.folder / f"{key}.json"
        return self.wait_for(lambda: peek_json(path), f"decision on {key}")
