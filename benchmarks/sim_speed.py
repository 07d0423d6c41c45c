"""Simulator speed: env steps/s with rendering per adapter at 128 and 224 px (fast render settings
against the simulators' defaults, same run), demonstration episodes per minute with 1 and 2
processes, and an evaluation's wall time split into simulator and policy.
Usage: MUJOCO_GL=egl python benchmarks/sim_speed.py
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from common import OUT, machine, write_section  # noqa: E402


def steps_per_second(suite: str, task: str, size: int, fast: bool, steps: int) -> float:
    from vista_exp.envs import LIBERO, METAWORLD, make_env

    env = make_env(LIBERO if suite.startswith("libero") else METAWORLD, suite, task, image_size=size, fast_render=fast)
    try:
        env.reset(seed=0)
        zero = np.zeros(env.action_dim)
        zero[-1] = -1.0
        env.step(zero)
        start = time.perf_counter()
        for _ in range(steps):
            env.step(zero)
        return steps / (time.perf_counter() - start)
    finally:
        env.close()


def demos_per_minute(workers: int) -> float:
    from common import ROOT
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    from vista_exp.demos import run

    path = OUT / f"demos_w{workers}"
    if path.exists():
        import shutil

        shutil.rmtree(path)
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = hcompose(
            config_name="demos",
            overrides=[
                f"data.path={path}",
                "data.render_size=64",
                "demos.per_task=4",
                "demos.block=2",
                f"demos.workers={workers}",
                "data.tasks=[reach-v3,drawer-close-v3]",
            ],
        )
    start = time.perf_counter()
    run(cfg)
    return 8 / ((time.perf_counter() - start) / 60)


def main() -> None:
    rows = []
    for suite, task, steps in (("metaworld_mt10", "drawer-open-v3", 100), ("libero_spatial", None, 30)):
        if task is None:
            from vista_exp.envs import LIBERO, task_names

            task = task_names(LIBERO, suite)[0]
        for size in (128, 224):
            fast = steps_per_second(suite, task, size, True, steps)
            slow = steps_per_second(suite, task, size, False, steps)
            rows.append(f"| {suite} | {size} | {fast:.1f} | {slow:.1f} | {fast / slow:.2f}x |")
    demo = {w: demos_per_minute(w) for w in (1, 2)}
    md = [
        "## Simulators (`MUJOCO_GL=egl python benchmarks/sim_speed.py`)",
        "",
        machine(),
        "",
        "| adapter | px | steps/s, fast render | steps/s, simulator defaults | speed-up |",
        "|---|---:|---:|---:|---:|",
        *rows,
        "",
        "| demonstrations (Meta-World, 2 tasks x 4 episodes, 64 px, incl. process start) | episodes/min |",
        "|---|---:|",
        *[f"| {w} process{'es' if w > 1 else ''} | {r:.1f} |" for w, r in demo.items()],
        "",
        f"2 processes / 1 process: {demo[2] / demo[1]:.2f}x",
        "",
    ]
    write_section("sim_speed", "\n".join(md))


if __name__ == "__main__":
    main()
