"""Episodes per minute: the runner's simulator subprocesses with one batched policy against OpenVLA's way of
evaluating (one simulator, a batch-1 policy, every frame rendered, episodes in sequence: eval.num_envs=1 with
every frame rendered), same policy, same seeds, same cores, on Meta-World and LIBERO-Spatial, with and without
visual conditioning; and the policy's share of the wall time in each.

The policies are the cpu profile's tiny model trained for a few steps (speed does not depend on how well it
acts; every episode runs its whole step budget). Usage: MUJOCO_GL=egl python benchmarks/eval_throughput.py
[--episodes 6] [--steps 80] [--num-envs 8 16] [--suites metaworld_mt10]
"""

from __future__ import annotations

import argparse
import os
import time

import torch
from common import OUT, compose, machine, write_section

os.environ.setdefault("MUJOCO_GL", "egl")
MW = ["reach-v3", "drawer-close-v3"]
COMPILE_SECONDS: list[float] = []


def policies() -> dict[str, str]:
    """A 4-DoF policy from Meta-World demonstrations and a 7-DoF one from a generated store, 64 px."""
    from vista_exp.data.synthetic import write_synthetic_store
    from vista_exp.train import run as train

    made = {}
    store = OUT / "eval_mw_store"
    if not (store / "stats.json").exists():
        from hydra import compose as hydra_compose
        from hydra import initialize_config_dir

        from vista_exp.cli import CONF_DIR
        from vista_exp.demos import run as demos

        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            demos(
                hydra_compose(
                    config_name="demos",
                    overrides=[
                        f"data.path={store}",
                        "data.render_size=64",
                        "demos.per_task=2",
                        "demos.block=1",
                        "demos.workers=2",
                        f"data.tasks=[{','.join(MW)}]",
                    ],
                )
            )
    seven = OUT / "eval_7dof_store"
    if not (seven / "stats.json").exists():
        write_synthetic_store(seven, n_episodes=8, image_size=64, seed=0)
    for name, data in (
        ("metaworld", ["data=metaworld_mt10", f"data.path={store}", f"data.tasks=[{','.join(MW)}]", "data.render_size=64"]),
        ("libero", [f"data.path={seven}"]),
    ):
        out = OUT / f"eval_policy_{name}"
        if not (out / "policy" / "policy.json").exists():
            train(_cfg(out, data))
        made[name] = str(out / "policy")
    return made


def _cfg(out, data):
    """The smoke profile's Stage 0 at 64 px, into out/."""
    from omegaconf import OmegaConf

    cfg = compose("profile=smoke", "model.image_size=64", "logger=csv", "trainer.progress_bar=none", "vc.enabled=false", *data)
    OmegaConf.set_struct(cfg, False)
    cfg.output_dir = str(out)
    return cfg


def jobs_for(suite: str, policy: str, episodes: int, steps: int, vc: bool):
    from vista_exp.envs import LIBERO, METAWORLD, task_names
    from vista_exp.eval.protocol import EvalJob

    libero = suite == "libero_spatial"
    # LIBERO's slots each play one task's episodes in order (its episodes depend on the simulator's history):
    # as many tasks as slots, the same number of episodes in all
    tasks = task_names(LIBERO, suite)[:5] if libero else MW
    per_task = max(1, episodes * 2 // 5) if libero else episodes
    seeds = tuple(range(per_task)) if libero else tuple(10**9 + i for i in range(per_task))
    return [
        EvalJob(
            policy=policy,
            env=LIBERO if libero else METAWORLD,
            suite=suite,
            task=t,
            seeds=seeds,
            init_states=libero,
            render_size=64,
            execute_horizon=4,
            max_steps=steps,
            wait_steps=10 if libero else 0,
            wait_action=(0, 0, 0, 0, 0, 0, -1.0) if libero else (0.0, 0.0, 0.0, -1.0),
            record_vc=vc,
            env_seed=0 if libero else None,
        )
        for t in tasks
    ]


def vectorised(jobs, num_envs: int, render_every_step: bool = False, compiled: bool = False) -> tuple[float, float, int]:
    """(wall seconds, the policy's share of it, episodes); num_envs 1: one simulator in this process. compiled:
    the compiled decode step (eval.compile=true), its compilation before the clock starts (COMPILE_SECONDS)."""
    from vista_exp.eval.runner import VectorRunner
    from vista_exp.models import load_policy

    torch.set_num_threads(2)
    policy = load_policy(jobs[0].policy)
    if compiled:  # every batch size a query can have: a VC-recording one decodes each measured row twice more
        start = time.perf_counter()
        policy.compile_decoding()
        policy.warm_decoding(num_envs * (3 if jobs[0].record_vc else 1))
        COMPILE_SECONDS.append(time.perf_counter() - start)
    start = time.perf_counter()
    rows = []
    VectorRunner(policy, jobs, num_envs, render_every_step=render_every_step).run(rows.append)
    wall = time.perf_counter() - start
    # the policy runs in this process only: its time over the wall time (slot shares add up to each call's time)
    return wall, sum(r.policy_seconds for r in rows) / wall, len(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10, help="Meta-World: episodes per task (2 tasks); LIBERO: 2/5 of it on 5 tasks")
    parser.add_argument("--steps", type=int, default=120, help="step budget per episode")
    parser.add_argument(
        "--num-envs",
        type=int,
        nargs="+",
        default=[8, 16],
        help="Meta-World simulator widths, each timed against the same one-simulator run (LIBERO: one slot per task)",
    )
    parser.add_argument("--suites", nargs="+", default=["metaworld_mt10", "libero_spatial"], choices=["metaworld_mt10", "libero_spatial"])
    args = parser.parse_args()
    made = policies()
    rows = []
    for suite in args.suites:
        name = "metaworld" if suite == "metaworld_mt10" else "libero"
        for vc in (False, True):
            jobs = jobs_for(suite, made[name], args.episodes, args.steps, vc)
            base_wall, base_policy, n = vectorised(jobs, 1, render_every_step=True)
            one_wall, _, o = vectorised(jobs, 1, render_every_step=True, compiled=True)  # eval.compile=auto's case
            one_compile = COMPILE_SECONDS[-1]
            for width in args.num_envs if suite == "metaworld_mt10" else [len(jobs)]:
                every_wall, _, k = vectorised(jobs, width, render_every_step=True)
                vec_wall, vec_policy, m = vectorised(jobs, width)
                fast_wall, fast_policy, f = vectorised(jobs, width, compiled=True)
                assert n == m == k == f == o
                rows.append(
                    f"| {suite} | {'yes' if vc else 'no'} | {n} | {60 * n / base_wall:.1f} | {100 * base_policy:.0f}% | "
                    f"{60 * n / one_wall:.1f} ({base_wall / one_wall:.2f}x, {one_compile:.0f} s) | "
                    f"{width} | {60 * n / every_wall:.1f} ({base_wall / every_wall:.2f}x) | "
                    f"{60 * n / vec_wall:.1f} | {100 * vec_policy:.0f}% | {base_wall / vec_wall:.2f}x | "
                    f"{60 * n / fast_wall:.1f} | {100 * fast_policy:.0f}% | {base_wall / fast_wall:.2f}x | {COMPILE_SECONDS[-1]:.0f} |"
                )
                print(rows[-1], flush=True)
    widths = " ".join(map(str, args.num_envs))
    write_section(
        "eval_throughput",
        "\n".join(
            [
                f"## Evaluation throughput (`MUJOCO_GL=egl python benchmarks/eval_throughput.py --episodes {args.episodes} "
                f"--steps {args.steps} --num-envs {widths} --suites {' '.join(args.suites)}`)\n",
                f"{machine()}; tiny model at 64 px, RHC 8-4, {args.steps} steps per episode; Meta-World 2 tasks x {args.episodes} "
                f"episodes, LIBERO-Spatial 5 tasks x {max(1, args.episodes * 2 // 5)} (one slot per task). "
                f"OpenVLA's way: eval.num_envs=1 (one simulator in this process), a batch-1 policy (2 threads), every frame rendered. "
                f"Vectorised: {widths} simulator subprocesses on Meta-World (5 on LIBERO), one batched policy (2 threads) in the main process. "
                "Policy share: the policy's time over wall time. "
                "The vectorised runner renders only the frames it looks at (before each query; every frame of a recorded video); "
                "the 'every frame' column renders all of them, as OpenVLA's way does, to show what batching alone gives. "
                "Compiled: the same run with the compiled decode step (eval.compile=true; OpenVLA's way is where eval.compile=auto "
                "turns it on); its compilation, for every batch size a query can have, is given apart and is not in the ep/min "
                "(an evaluation pays it once, before its first episode).\n",
                "| suite | VC recorded | episodes | OpenVLA's way ep/min | policy share | OpenVLA's way, compiled ep/min (speed-up, compilation) | "
                "simulators | vectorised, every frame rendered, ep/min | "
                "vectorised ep/min | policy share | speed-up | vectorised, compiled ep/min | policy share | speed-up | compilation (s) |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
                *rows,
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
