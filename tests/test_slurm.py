"""vista-run sweeps on a real SLURM (scripts/slurm_local.sh: one node, slurmctld, slurmd, slurmdbd for sacct),
through the project's `hydra/launcher=slurm_cpu` (hydra-submitit-launcher): a two-job sweep that shares its
stages, and jobs preempted mid-Stage-0 with `scancel --signal=TERM`, one task and a 2-task DDP job, that
checkpoint at one step boundary, requeue themselves, resume and end with the uninterrupted weights.

Skipped, with the reason, where no SLURM controller answers; .ci/run starts one first (`make test-slurm`
runs these alone). SLURM holds a requeued job back for about 120 s; the tests start it at once instead."""

from __future__ import annotations

import hashlib
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import clis
import pytest
from test_scale_out import smoke_options, smoke_run

from vista_exp.pipeline import trained_counts

BIN = Path(sys.executable).parent


def slurm_answers() -> bool:
    """A controller lists a usable node and accounting answers (submitit polls job states with sacct)."""
    if shutil.which("sinfo") is None or shutil.which("sacct") is None:
        return False
    try:
        states = subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True, timeout=20)
        sacct = subprocess.run(["sacct", "-n", "-X", "-S", "now"], capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return states.returncode == 0 and sacct.returncode == 0 and bool(re.search(r"idle|mixed|allocated", states.stdout))


pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not slurm_answers(), reason="no SLURM controller answers here (bash scripts/slurm_local.sh start)"),
]


def options(store: Path, artifacts: Path, *extra: str) -> list[str]:
    # each step's row reaches metrics.csv: the test sees how far a job is
    return [*smoke_options(store, artifacts), "logger.csv.flush_every_n_steps=1", *extra]


def sweep(sweep_dir: Path, store: Path, artifacts: Path, *extra: str, tasks: int = 1):
    """`vista-run -m hydra/launcher=slurm_cpu ...`, asking for what this node has (1 CPU per task, 4 GB)."""
    cmd = [
        str(BIN / "vista-run"),
        "-m",
        "hydra/launcher=slurm_cpu",
        "hydra.launcher.cpus_per_task=1",
        f"hydra.launcher.tasks_per_node={tasks}",
        "hydra.launcher.mem_gb=4",
        f"hydra.sweep.dir={sweep_dir}",
        *options(store, artifacts, *extra),
    ]
    return clis.popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def local_run(job: Path, store: Path, artifacts: Path, *extra: str) -> None:
    """The same pipeline outside SLURM, uninterrupted."""
    proc = smoke_run(store, artifacts, job, "logger.csv.flush_every_n_steps=1", *extra)
    _, err = clis.communicate(proc, 900)
    assert proc.returncode == 0, err[-3000:]


def weights(artifacts: Path) -> dict[str, str]:
    """artifact folder name -> sha256 of its policy's weights."""
    return {f.name: hashlib.sha256((f / "policy" / "model.safetensors").read_bytes()).hexdigest() for f in artifacts.glob("stage*-*")}


def job_ids(sweep_dir: Path) -> list[str]:
    folder = sweep_dir / ".submitit"
    return sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name.isdigit()) if folder.exists() else []


def wait_for_steps(sweep_dir: Path, artifacts: Path, steps: int, proc, timeout: float = 300) -> str:
    """The job id, once its Stage 0 has logged `steps` steps (its staging folder's metrics.csv)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        rows = [line for f in artifacts.glob(".stage0-*.staging/csv/metrics.csv") for line in f.read_text().splitlines()[1:]]
        if len(rows) >= steps and job_ids(sweep_dir):
            return job_ids(sweep_dir)[0]
        time.sleep(0.5)
    raise AssertionError(f"Stage 0 did not log {steps} steps within {timeout} s")


def start_now_when_requeued(job: str, timeout: float = 120) -> None:
    """SLURM holds a requeued job back for about 120 s (its BeginTime); the test lets it start at once."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        reason = subprocess.run(["squeue", "-h", "-j", job, "-o", "%T %r"], capture_output=True, text=True, timeout=30).stdout.split()
        if reason[:2] == ["PENDING", "BeginTime"]:
            subprocess.run(["scontrol", "update", f"JobId={job}", "StartTime=now"], check=True, timeout=30)
            return
        if reason and reason[0] == "RUNNING" and job_states(job, 0)[:1] == ["REQUEUED"]:
            return  # already running again
        time.sleep(1)


def job_states(job: str, timeout: float = 120) -> list[str]:
    """The job's states in sacct, each run of it (-D), once its last run has ended: the sweep may return
    while SLURM still finishes the job's last step."""
    deadline = time.monotonic() + timeout
    while True:
        done = subprocess.run(["sacct", "-n", "-D", "-X", "-j", job, "-o", "State"], capture_output=True, text=True, timeout=30)
        states = done.stdout.split()
        if (states and states[-1] not in ("RUNNING", "COMPLETING", "PENDING")) or time.monotonic() > deadline:
            return states
        time.sleep(1)


def task_logs(sweep_dir: Path, job: str, suffix: str) -> list[str]:
    return [p.read_text() for p in sorted((sweep_dir / ".submitit" / job).glob(f"{job}_*_log.{suffix}"))]


def test_a_two_job_sweep_on_slurm_trains_the_shared_stages_once_and_equals_a_local_run(store_path, tmp_path):
    tracks = ("tracks.segment_length=8", "tracks.segment_stride=4", f"tracks.path={tmp_path / 'tracks'}")
    proc = sweep(tmp_path / "sweep", store_path, tmp_path / "slurm", *tracks, "stage2.gamma=0,0.1")
    out, err = clis.communicate(proc, 1200)
    assert proc.returncode == 0, err[-3000:]
    assert len(job_ids(tmp_path / "sweep")) == 1  # one array of two jobs
    assert trained_counts(tmp_path / "slurm") == {"stage0": 1, "stage1": 1, "stage2": 2}
    local_run(tmp_path / "job", store_path, tmp_path / "local", *tracks, "stage2.gamma=0.1")
    slurm, local = weights(tmp_path / "slurm"), weights(tmp_path / "local")
    assert set(local) <= set(slurm) and all(slurm[name] == digest for name, digest in local.items())
    assert not list(tmp_path.rglob(".ranks"))


@pytest.mark.parametrize("tasks", [1, 2], ids=["one task", "2-task DDP"])
def test_a_job_preempted_mid_stage0_requeues_itself_and_ends_with_the_uninterrupted_weights(store_path, tmp_path, tasks):
    """SIGTERM from `scancel --signal=TERM` reaches every task; the ranks agree on the stop at a step boundary
    (one all-reduced flag per step, never a collective inside the signal handler), rank 0 writes the one
    checkpoint and requeues the job, and the requeued job resumes from it."""
    extra = ["pipeline.stages=[stage0]", "stage0.max_steps=40", "seed=0"]
    if tasks == 2:
        extra += ["trainer.devices=2", "trainer.strategy=ddp", "data.batch_size=4"]
    sweep_dir, artifacts = tmp_path / "sweep", tmp_path / "slurm"
    proc = sweep(sweep_dir, store_path, artifacts, *extra, tasks=tasks)
    job = wait_for_steps(sweep_dir, artifacts, 5, proc)
    subprocess.run(["scancel", "--signal=TERM", job], check=True, timeout=30)
    local_run(tmp_path / "job", store_path, tmp_path / "local", *extra)  # while SLURM holds the requeued job back
    start_now_when_requeued(job)
    out, err = clis.communicate(proc, 900)
    assert proc.returncode == 0, err[-3000:]
    said = "".join(task_logs(sweep_dir, job, "err"))
    stops = re.findall(r"sft: stopped by SIGTERM at step (\d+); checkpoint", said)
    assert len(stops) == tasks and len(set(stops)) == 1, said[-3000:]  # every rank, at the same step
    assert said.count("Requeued: the job resumes from it.") == 1, said[-3000:]  # rank 0 alone requeues
    resumed = "".join(task_logs(sweep_dir, job, "out"))
    assert f"resumed at step {stops[0]}" in resumed, resumed[-3000:]
    states = job_states(job)
    assert states[0] == "REQUEUED" and states[-1] == "COMPLETED", states
    assert weights(artifacts) == weights(tmp_path / "local")
    assert not list(tmp_path.rglob(".ranks")) and not list(artifacts.glob(".*.staging"))
