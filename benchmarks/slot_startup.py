"""Simulator slots' start-up: how long an evaluation waits before its first policy query, forked from a
forkserver that has imported the simulator once (the default) against spawned into fresh interpreters.

Each measurement runs in a fresh process (the forkserver starts with that process's first evaluation), which
starts `--num-envs` slots and begins one episode in each (the simulator built, reset and the first frame
rendered). Usage: MUJOCO_GL=egl python benchmarks/slot_startup.py [--num-envs 8] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")
SUITES = {"metaworld_mt10": ["reach-v3", "drawer-close-v3"], "libero_spatial": None}


def child(suite: str, method: str, num_envs: int) -> dict:
    """Start num_envs slots with `method` and begin an episode in each: wall seconds and the slots' CPU seconds."""
    import psutil

    from vista_exp.envs import LIBERO, METAWORLD, task_names
    from vista_exp.eval.protocol import EvalJob
    from vista_exp.eval.runner import make_vector_env

    libero = suite == "libero_spatial"
    env = LIBERO if libero else METAWORLD
    tasks = SUITES[suite] or task_names(env, suite)[:num_envs]
    job = EvalJob(
        policy="none",
        env=env,
        suite=suite,
        task=tasks[0],
        seeds=(0,),
        init_states=libero,
        render_size=128,
        execute_horizon=4,
        max_steps=10,
        wait_steps=10 if libero else 0,
        wait_action=(0, 0, 0, 0, 0, 0, -1.0) if libero else (0.0, 0.0, 0.0, -1.0),
        env_seed=0 if libero else None,
    )
    start = time.perf_counter()
    vec = make_vector_env(job, num_envs, start_method=None if method == "forkserver" else method)
    vec.reset()
    begun = vec.call("begin", [(tasks[i % len(tasks)], i, True) for i in range(num_envs)])
    wall = time.perf_counter() - start
    assert all(isinstance(b, tuple) and b[0] != "error" for b in begun), begun
    me = psutil.Process()
    cpu = sum(p.cpu_times().user + p.cpu_times().system for p in me.children(recursive=True))
    vec.close(terminate=True)
    return {"wall": wall, "cpu": cpu}


def measure(suite: str, method: str, num_envs: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", suite, method, str(num_envs)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=8, help="slots on Meta-World (LIBERO: 5, one per task as in eval_throughput)")
    parser.add_argument("--repeats", type=int, default=3, help="fresh processes per cell (the median is reported)")
    parser.add_argument("--child", nargs=3, metavar=("SUITE", "METHOD", "N"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0], args.child[1], int(args.child[2]))))
        return
    from common import machine, write_section

    rows = []
    for suite in SUITES:
        n = args.num_envs if suite == "metaworld_mt10" else 5
        cells = {m: [measure(suite, m, n) for _ in range(args.repeats)] for m in ("spawn", "forkserver")}
        wall = {m: statistics.median(c["wall"] for c in cells[m]) for m in cells}
        cpu = {m: statistics.median(c["cpu"] for c in cells[m]) for m in cells}
        rows.append(
            f"| {suite} | {n} | {wall['spawn']:.1f} | {cpu['spawn']:.1f} | {wall['forkserver']:.1f} | {cpu['forkserver']:.1f} | "
            f"{wall['spawn'] / wall['forkserver']:.2f}x |"
        )
        print(rows[-1], flush=True)
    write_section(
        "slot_startup",
        "\n".join(
            [
                f"## Simulator slots' start-up (`MUJOCO_GL=egl python benchmarks/slot_startup.py --num-envs {args.num_envs} "
                f"--repeats {args.repeats}`)\n",
                f"{machine()}; 128 px; from creating the vector env to one episode begun in every slot (simulator built, reset, "
                f"first frame rendered); median of {args.repeats} fresh processes. CPU: the slots' and the server's CPU seconds.\n",
                "| suite | slots | spawn: wall s | spawn: CPU s | forkserver: wall s | forkserver: CPU s | speed-up |",
                "|---|---:|---:|---:|---:|---:|---:|",
                *rows,
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
