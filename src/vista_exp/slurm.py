"""Hydra callback: a SLURM sweep's per-node request is checked against the partition before any job is
submitted. SLURM accepts a job that asks more CPUs or memory than any node of its partition has, and leaves it
pending for ever (squeue's reason: PartitionConfig) while the sweep waits on it; here it is one message with
the fix, before anything is submitted or written."""

from __future__ import annotations

import shutil
import subprocess

from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from vista_exp.errors import VistaError, exit_with


def partition_nodes(partition: str | None) -> tuple[str, list[tuple[int, int]]] | None:
    """(the partition's name, (CPUs, memory in MB) per node) from sinfo; `partition` None is the default one.
    None where sinfo is absent or fails (not a SLURM machine: submitit says so itself)."""
    sinfo = shutil.which("sinfo")
    if sinfo is None:
        return None
    try:
        done = subprocess.run([sinfo, "-h", "-N", "-o", "%P %c %m"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if done.returncode:
        return None
    rows = [line.split() for line in done.stdout.splitlines() if len(line.split()) == 3]
    name = partition or next((p.rstrip("*") for p, _, _ in rows if p.endswith("*")), None)  # sinfo stars the default
    nodes = [(int(c.rstrip("+")), int(m.rstrip("+"))) for p, c, m in rows if p.rstrip("*") == name]
    return (name, nodes) if name else None


def request_problem(launcher: DictConfig, partition: tuple[str, list[tuple[int, int]]]) -> VistaError | None:
    """The launcher's per-node request (cpus_per_task x tasks_per_node CPUs, mem_gb) against the partition's nodes."""
    name, nodes = partition
    cpus = int(launcher.get("cpus_per_task") or 1) * int(launcher.get("tasks_per_node") or 1)
    mem_gb = launcher.get("mem_gb")
    if not nodes:
        return VistaError(f"hydra.launcher.partition={name!r} has no nodes (sinfo)", "name a partition sinfo lists")
    if any(cpus <= c and (mem_gb is None or float(mem_gb) * 1024 <= m) for c, m in nodes):
        return None
    most_cpus, most_mb = max(c for c, _ in nodes), max(m for _, m in nodes)
    fit_gb = int(most_mb // 1024)
    return VistaError(
        f"each SLURM job asks a node for {cpus} CPUs (hydra.launcher.cpus_per_task x tasks_per_node) and {mem_gb} GB, "
        f"but the nodes of partition {name!r} have at most {most_cpus} CPUs and {most_mb / 1024:.1f} GB: SLURM would leave every job pending",
        f"ask for what a node has, e.g. hydra.launcher.cpus_per_task={max(1, most_cpus // int(launcher.get('tasks_per_node') or 1))} "
        f"hydra.launcher.mem_gb={max(1, fit_gb)}, or choose another hydra.launcher.partition",
    )


class SlurmRequestCheck(Callback):
    """On a multirun through submitit's SLURM launcher, stop before submitting when no node can run a job."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        launcher = config.hydra.get("launcher")
        if launcher is None or "SlurmLauncher" not in str(launcher.get("_target_", "")):
            return
        partition = partition_nodes(launcher.get("partition"))
        problem = request_problem(launcher, partition) if partition is not None else None
        if problem is not None:
            exit_with(problem)
