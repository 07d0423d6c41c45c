"""Mid-stage checkpoints: a stage killed, preempted or stopped resumes where it was, not from step 0.

Every `stage.checkpoint_every` optimizer steps (and at once on SIGTERM, what SLURM sends before it preempts
a job) the stage's folder gets checkpoints/last.ckpt, written to a temporary and renamed, holding:
- the trainable parameters only (frozen weights are rebuilt from the config or the parent policy, so a
  LoRA stage of a 7B model checkpoints its adapters, not 15 GB);
- the optimizer and scheduler states and Lightning's loop progress (Lightning's own checkpoint);
- the random states of Python, numpy and torch (CPU and CUDA), restored when training restarts;
- the callbacks' states (the visual-conditioning curve so far).
The data position needs nothing stored: the batch sampler starts each iteration at global_step x accumulation
passes (data/batching.py), and each sample's draws are seeded by its own key. So on the CPU a resumed stage
ends with the weights an uninterrupted run ends with, bit for bit (tests/test_resume.py).

Fault injection: VISTA_KILL_AT="<stage>@<step>[:saving|:policy]" makes the stage signal its own process once
optimizer step <step> has ended (after that step's checkpoint, if one is due); with `:saving` in the middle
of that step's checkpoint write (half the temporary written, the rename not done); with `:policy` as the
trained policy starts to be written. The signal is SIGKILL, or SIGTERM with VISTA_KILL_SIGNAL=TERM (a
preemption, whose handlers run). <stage> is the stage's name (sft, co_sft, track_dpo, distill) and `*`
matches any. VISTA_KILL_RANK=<global rank> signals that rank alone (the default: every rank), as a
preemption that reaches one process of a DDP job first. The resume tests place kills with it exactly where they mean to, rather than where a machine's
speed lets a watcher's signal land.

A checkpoint is only ever loaded with torch.load(weights_only=True), which refuses any pickled callable
instead of running it: an artifact folder may be shared, and a `last.ckpt` planted in a stage's staging
folder must not run code in the next user's resume. Everything the checkpoint holds (Lightning's loops,
optimizer and scheduler states, hyper-parameters, our callbacks' states and random states) is tensors,
numbers, strings and containers, which weights_only accepts as they are: no extra safe globals are added.
"""

from __future__ import annotations

import os
import pickle
import random
import re
import signal
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import lightning as L
import numpy as np
import torch

from vista_exp.errors import VistaError, full_disk_error
from vista_exp.fileio import read_json, write_json

CHECKPOINT = "last.ckpt"
PROGRESS = ".progress.json"  # a spawned rank 0's training progress, for the process that called fit (in the stage folder)
# what every checkpoint StageCheckpoints writes holds at its top level
OWN_KEYS = ("global_step", "state_dict", "loops", "rng_states")


def checkpoint_path(out: str | os.PathLike) -> Path:
    return Path(out) / "checkpoints" / CHECKPOINT


class UntrustedCheckpoint(VistaError):
    """A checkpoint file this project did not write (or cannot read): refused, and left where it is."""


def load_checkpoint(path: str | os.PathLike) -> dict:
    """A stage checkpoint loaded without running any pickled code (torch.load(weights_only=True), tensors
    memory-mapped from the file); a file that is not one StageCheckpoints wrote raises an UntrustedCheckpoint naming it."""
    path = Path(path)
    fix = (
        f"delete '{path}' (the stage then starts again from step 0), and check who can write to "
        f"'{path.parent.parent}': only this project's runs write checkpoints there"
    )
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True, mmap=zipfile.is_zipfile(path))
    except pickle.UnpicklingError as err:  # weights_only refused it: a callable (what a payload needs) or not a pickle
        found = re.search(r"unsupported GLOBAL (\S+)", str(err), re.IGNORECASE)
        what = f"its pickle would call {found.group(1)}" if found else "it is not a pickle of tensors and plain containers"
        raise UntrustedCheckpoint(
            f"'{path}' is not a checkpoint this project wrote: {what}; it was not loaded, and nothing in it ran", fix
        ) from None
    except (OSError, RuntimeError, EOFError, ValueError) as err:
        raise UntrustedCheckpoint(
            f"'{path}' is not a readable checkpoint ({type(err).__name__}: {str(err).splitlines()[0][:200]})", fix
        ) from None
    if not isinstance(checkpoint, dict) or any(k not in checkpoint for k in OWN_KEYS):
        raise UntrustedCheckpoint(f"'{path}' is not a checkpoint this project wrote (it lacks {', '.join(OWN_KEYS)})", fix)
    return checkpoint


def rng_states() -> dict:
    """The random states in types torch.load(weights_only=True) accepts (tensors, ints, tuples, lists)."""
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    states = {
        "python": random.getstate(),
        "numpy": [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(gauss)],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        states["cuda"] = torch.cuda.get_rng_state_all()
    return states


def set_rng_states(states: dict) -> None:
    random.setstate(tuple(states["python"][:1]) + (tuple(states["python"][1]),) + tuple(states["python"][2:]))
    name, keys, pos, has_gauss, gauss = states["numpy"]
    np.random.set_state((name, keys.numpy().astype(np.uint32), pos, has_gauss, gauss))
    torch.set_rng_state(states["torch"])
    if "cuda" in states and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(states["cuda"])


KILL_POINTS = ("after", "saving", "policy")  # after the step (and its checkpoint); mid-checkpoint; as the policy is written


def kill_point(stage: str) -> tuple[int, str] | None:
    """(step, point) where VISTA_KILL_AT=<stage>@<step>[:saving|:policy] asks this stage to signal itself, or None."""
    spec = os.environ.get("VISTA_KILL_AT")
    if not spec:
        return None
    try:
        name, rest = spec.split("@")
        step, _, point = rest.partition(":")
        point = point or "after"
        if point not in KILL_POINTS:
            raise ValueError(point)
        kill_signal()
        return (int(step), point) if name in (stage, "*") else None
    except ValueError:
        raise VistaError(
            f"VISTA_KILL_AT={spec!r} / VISTA_KILL_SIGNAL={os.environ.get('VISTA_KILL_SIGNAL')!r} is not <stage>@<step>[:saving|:policy] / KILL|TERM",
            "unset them, or e.g. VISTA_KILL_AT=sft@5 VISTA_KILL_SIGNAL=TERM",
        ) from None


def kill_rank() -> int | None:
    """VISTA_KILL_RANK: the one global rank that signals itself (None: every rank)."""
    rank = os.environ.get("VISTA_KILL_RANK")
    if rank is None:
        return None
    if not rank.isdigit():
        raise VistaError(f"VISTA_KILL_RANK={rank!r} is not a global rank", "unset it, or e.g. VISTA_KILL_RANK=1")
    return int(rank)


def kill_signal() -> signal.Signals:
    """VISTA_KILL_SIGNAL: KILL (the default: no handler runs) or TERM (a preemption: the handlers run)."""
    name = os.environ.get("VISTA_KILL_SIGNAL", "KILL")
    if name not in ("KILL", "TERM"):
        raise ValueError(name)
    return signal.Signals[f"SIG{name}"]


def kill_self() -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os.kill(os.getpid(), kill_signal())


class StageCheckpoints(L.Callback):
    """Writes <out>/checkpoints/last.ckpt every `every` optimizer steps (None: only on SIGTERM) and restores
    the random states when a stage is resumed from it.

    accumulation: passes per optimizer step (a checkpoint is only taken between steps); stage: the stage's name
    (for VISTA_KILL_AT).

    SIGTERM: Lightning's own handler broadcasts to the other ranks from inside the handler, so a rank that the
    signal finds inside another collective (backward's gradient all-reduce) never answers and a DDP job
    deadlocks. This callback replaces it once Lightning has installed it: the handler only notes the signal
    (and passes it on to the processes the launcher started, as Lightning's does), and at every step boundary
    the ranks all-reduce the note (`stop_agreed`), a collective each of them reaches after the same step. So
    every rank stops after the same step, with one checkpoint of it."""

    def __init__(self, out: str | os.PathLike, every: int | None, accumulation: int = 1, stage: str = ""):
        self.path = checkpoint_path(out)
        self.kill_at = kill_point(stage)
        self.kill_rank = kill_rank()
        self.sigterm = False  # this rank was sent SIGTERM during fit
        self.every = int(every) if every else None
        self.accumulation = max(1, int(accumulation))
        self.saved_step = -1
        self.resumed_step: int | None = None  # the step training resumed from (None: from the start)
        self.earlier_seconds = 0.0  # training time of the runs before this one, up to the checkpoint resumed from
        self.earlier_metrics: dict[str, float] = {}  # the logged metrics at the checkpoint resumed from
        self.spawned_steps: int | None = None  # the steps a spawned rank 0 trained (take_spawned_progress)
        self._made_in = os.getpid()  # a rank spawned inside fit runs a pickled copy of this callback elsewhere
        self._started: float | None = None
        self._rng: dict | None = None

    def resume_from(self) -> str | None:
        """The checkpoint this stage resumes from, or None (a fresh start). It is checked first (load_checkpoint):
        a foreign or damaged file stops the stage with one message before anything else reads it."""
        if not self.path.exists():
            return None
        load_checkpoint(self.path)
        return str(self.path)

    def setup(self, trainer, pl_module, stage: str) -> None:
        pl_module.strict_loading = False  # the checkpoint holds the trainable tensors only
        self.sigterm = False

    def on_sanity_check_start(self, trainer, pl_module) -> None:
        self.note_sigterm(trainer)

    def note_sigterm(self, trainer) -> None:
        """Put the noting handler in place of Lightning's, which fit installs after setup and on_fit_start
        (and restores the handler before it at its end)."""
        if signal.getsignal(signal.SIGTERM) is getattr(self, "_handler", None):
            return

        def noted(signum, frame) -> None:
            launcher = trainer.strategy.launcher
            if not self.sigterm and launcher is not None:
                launcher.kill(signum)
            self.sigterm = True

        self._handler = noted
        signal.signal(signal.SIGTERM, noted)

    def stop_agreed(self, trainer) -> bool:
        """Whether any rank was sent SIGTERM, agreed by all of them: one all-reduce of a flag [1] per step."""
        if trainer.world_size == 1 or not torch.distributed.is_initialized():
            return self.sigterm
        flag = torch.tensor([int(self.sigterm)], device=trainer.strategy.root_device)
        torch.distributed.all_reduce(flag, op=torch.distributed.ReduceOp.MAX)
        return bool(flag.item())

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if (batch_idx + 1) % self.accumulation:  # mid-accumulation: the step is not complete
            return
        step = trainer.global_step
        killed_here = self.kill_at == (step, "after") and self.kill_rank in (None, trainer.global_rank)
        preempted = killed_here and kill_signal() == signal.SIGTERM
        if preempted:  # a SIGTERM during this step: what it leaves is the stop checkpoint below
            kill_self()
        stop = self.stop_agreed(trainer)
        # the last step is checkpointed too: a stage stopped while its policy is written then resumes with
        # nothing left to train, and only writes the policy
        due = self.every is not None and (step % self.every == 0 or step >= trainer.max_steps)
        if (due or stop) and step != self.saved_step:
            self.save(trainer)
        if killed_here and not preempted:
            kill_self()
        if stop:
            from lightning.pytorch.utilities.exceptions import SIGTERMException

            raise SIGTERMException

    def save(self, trainer: L.Trainer) -> None:
        tmp = self.path.with_name(f".{CHECKPOINT}.tmp")
        if trainer.is_global_zero:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        trainer.strategy.barrier()
        try:
            # every rank takes part (FSDP gathers); rank 0 writes. weights_only=False: the optimizer and the loops
            # too, for resume (said, so that Lightning does not print its default at every save)
            trainer.save_checkpoint(tmp, weights_only=False)
        except BaseException as err:
            written = tmp.stat().st_size if tmp.exists() else 0
            tmp.unlink(missing_ok=True)  # the last whole checkpoint stays the resume point
            full = full_disk_error(err, self.path, written)
            if full is not None:
                full.keeps_output = self.saved_step >= 0  # the last checkpoint is the way back
                raise full from None
            raise
        if self.kill_at == (trainer.global_step, "saving") and self.kill_rank in (None, trainer.global_rank):
            os.truncate(tmp, tmp.stat().st_size // 2)
            kill_self()
        if trainer.is_global_zero:
            os.replace(tmp, self.path)
        trainer.strategy.barrier()
        self.saved_step = trainer.global_step

    def saved(self) -> str:
        """What a stopped stage leaves to resume from, for its last message."""
        if self.saved_step < 0:
            return "nothing was saved: a re-run starts the stage from step 0"
        return f"checkpoint {self.path} holds step {self.saved_step}"

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        trainable = {name for name, p in pl_module.named_parameters() if p.requires_grad}
        checkpoint["state_dict"] = {k: v for k, v in checkpoint["state_dict"].items() if k in trainable}
        checkpoint["rng_states"] = rng_states()
        checkpoint["train_seconds"] = self.seconds()
        # a stage resumed at its last step trains nothing, so logs nothing: its summary reports these instead
        checkpoint["stage_metrics"] = {k: float(v) for k, v in trainer.callback_metrics.items()}

    def seconds(self) -> float:
        """Training time up to now, summed over the runs that reached this point (a resumed stage's whole cost)."""
        return self.earlier_seconds + (time.perf_counter() - self._started if self._started is not None else 0.0)

    def on_train_end(self, trainer, pl_module) -> None:
        """Rank 0 of a strategy whose ranks are spawned inside fit (ddp_spawn: this callback was pickled into
        another process) leaves what the stage's summary reports in the stage folder's .progress.json: the
        process that called fit gets back the weights and the metrics, but its own trainer never stepped
        (global_step 0). take_spawned_progress reads and removes it."""
        if trainer.is_global_zero and os.getpid() != self._made_in:
            progress = {"resumed_step": self.resumed_step, "earlier_seconds": self.earlier_seconds, "earlier_metrics": self.earlier_metrics}
            write_json(self.path.parent.parent / PROGRESS, {"steps": trainer.global_step, **progress})

    def take_spawned_progress(self, trainer) -> None:
        """In the process that called fit: adopt what ddp_spawn's rank 0 left (on_train_end), if it left it."""
        path = self.path.parent.parent / PROGRESS
        if not trainer.is_global_zero or not path.exists():  # another rank's folder may be rank 0's (vista-run)
            return
        left = read_json(path)
        path.unlink()
        if trainer.global_step:  # fit ran in this process: its own trainer and callback know
            return
        self.spawned_steps = int(left["steps"])
        self.resumed_step, self.earlier_seconds, self.earlier_metrics = (
            left["resumed_step"],
            left["earlier_seconds"],
            left["earlier_metrics"],
        )

    def on_load_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        self._rng = checkpoint.get("rng_states")
        self.resumed_step = self.saved_step = int(checkpoint["global_step"])
        self.earlier_seconds = float(checkpoint.get("train_seconds", 0.0))
        self.earlier_metrics = dict(checkpoint.get("stage_metrics", {}))
        # here, not at train start: a stage resumed at its last step trains nothing and never starts
        print(f"resumed at step {self.resumed_step} from {self.path}")

    def on_train_start(self, trainer, pl_module) -> None:
        self.note_sigterm(trainer)
        self._started = time.perf_counter()
        if self._rng is None:  # a fresh start
            return
        set_rng_states(self._rng)  # the data position needs nothing: the sampler reads the restored global step
        self._rng = None


def quiet_resume_warning() -> None:
    """Lightning warns that a mid-epoch resume with a plain DataLoader is unreliable; ours sets the sampler's
    position itself (StageCheckpoints.on_train_start), so the warning would mislead."""
    warnings.filterwarnings("ignore", message=".*resuming from a checkpoint that ended before the epoch ended.*")


def requeue_if_slurm() -> bool:
    """Under SLURM, put this job back in the queue (it resumes from its checkpoint); True when requeued."""
    job = os.environ.get("SLURM_JOB_ID")
    if not job:
        return False
    if os.environ.get("SLURM_ARRAY_JOB_ID"):
        job = f"{os.environ['SLURM_ARRAY_JOB_ID']}_{os.environ['SLURM_ARRAY_TASK_ID']}"
    try:
        done = subprocess.run(["scontrol", "requeue", job], capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired) as err:
        print(f"could not requeue SLURM job {job}: {err}", file=sys.stderr)
        return False
    if done.returncode:
        print(f"could not requeue SLURM job {job}: {done.stderr.strip()}", file=sys.stderr)
    return done.returncode == 0
