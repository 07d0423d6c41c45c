"""The machine's idle CPU while the vectorised runner evaluates: the most that overlapping the simulators' steps
with the policy call (two slot groups whose query phases alternate) could gain. The runner steps every slot
on the same query phase, so the policy and the simulators take turns; the turns leave a core idle only where
neither side keeps it busy. Idle is read from /proc/stat (all processes: the simulator subprocesses and the
policy in this one) over each evaluation, on eval_throughput.py's policies, jobs and simulator counts.

Usage: MUJOCO_GL=egl python benchmarks/eval_idle.py [--episodes 10] [--steps 120]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from common import machine, write_section
from eval_throughput import jobs_for, policies, vectorised

os.environ.setdefault("MUJOCO_GL", "egl")
SIMULATORS = {"metaworld_mt10": 16, "libero_spatial": 5}  # eval_throughput.py's largest count per suite


def cpu_jiffies() -> tuple[int, int]:
    """(all, idle) CPU time since boot over every core, in jiffies (/proc/stat's first line; idle with iowait)."""
    fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    return sum(fields), fields[3] + fields[4]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--episodes", type=int, default=10, help="Meta-World: episodes per task (2 tasks); LIBERO: 2/5 of it on 5 tasks")
    parser.add_argument("--steps", type=int, default=120, help="step budget per episode")
    args = parser.parse_args()
    made = policies()
    rows = []
    for suite, simulators in SIMULATORS.items():
        policy = made["metaworld" if suite == "metaworld_mt10" else "libero"]
        for vc in (False, True):
            jobs = jobs_for(suite, policy, args.episodes, args.steps, vc)
            total, idle = cpu_jiffies()
            wall, share, episodes = vectorised(jobs, simulators)
            total_after, idle_after = cpu_jiffies()
            spare = (idle_after - idle) / max(total_after - total, 1)
            rows.append(
                f"| {suite} | {'yes' if vc else 'no'} | {simulators} | {episodes} | {episodes / wall * 60:.1f} | {share:.0%} | {spare:.1%} |"
            )
    md = [
        "## CPU left idle by the vectorised runner (`MUJOCO_GL=egl python benchmarks/eval_idle.py`)",
        "",
        f"{machine()}, {os.cpu_count()} cores; eval_throughput.py's tiny policies at 64 px, RHC 8-4, {args.steps} steps per "
        "episode. Idle: the share of all cores' time that no process used during the evaluation (/proc/stat), the "
        "most that overlapping the simulators' steps with the policy call could add.",
        "",
        "| suite | VC recorded | simulators | episodes | ep/min | policy share | CPU idle |",
        "|---|---|---:|---:|---:|---:|---:|",
        *rows,
    ]
    write_section("eval_idle", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
