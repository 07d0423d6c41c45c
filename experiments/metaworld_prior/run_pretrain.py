"""`make pretrain`: the project's own pretrained tiny VLA, multi-task Stage 0 on Meta-World MT50, resumable.

Scripted demonstrations of the 43 training tasks (split.yaml: MT50 minus the study's tasks and the held-out
ones) -> a random snapshot of OpenVLA's architecture at the cpu profile's size in the released layout
(`vista-snapshot init`, its vocabulary every MT50 prompt) -> multi-task Stage 0 SFT from it, H = 8 chunks,
evaluated on the training tasks with the blind baseline -> the same policy on the held-out tasks, zero-shot ->
the trained policy as a snapshot in the released layout, with its dataset_statistics.json (`vista-snapshot
export`: outputs/prior/prior; any stage starts from it with model=prismatic_cpu model.path=...) -> report.

Run by vista_exp.campaign: stopped anywhere, the same command finishes it; --publish puts the generated table
into this folder's README.

Usage: python experiments/metaworld_prior/run_pretrain.py [--out outputs/prior] [--only PHASE ...] [--list] [--publish]
"""

from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import OmegaConf

from vista_exp.campaign import Campaign, run
from vista_exp.envs.metaworld_env import SUITES

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent
SPLIT = OmegaConf.load(HERE / "split.yaml")
HELD_OUT = list(SPLIT.held_out)
TRAIN = [t for t in SUITES["metaworld_mt50"] if t not in set(SPLIT.study) | set(HELD_OUT)]


def task_list(tasks: list[str]) -> str:
    return "[" + ",".join(tasks) + "]"


def phases(out: Path) -> list[tuple[str, list[str]]]:
    """(name, argv) of every phase, in the order they run."""
    store, init, job = out / "store", out / "init", out / "runs" / "prior" / "0"
    data = ["data=metaworld_mt50", f"data.tasks={task_list(TRAIN)}", "data.render_size=128", f"data.path={store}"]
    common = data + [
        f"pipeline.artifacts={out / 'artifacts'}",
        "profile=cpu",
        "logger=csv",
        "model=prismatic_cpu",
        f"model.path={init}",
        "data.batch_size=32",  # the cpu profile's batch
        "trainer.max_steps=6000",  # 192K samples, about 5 passes over the 43 tasks' frames: 65-70 min on 2 cores
        "eval.execute_horizon=4",  # RHC 8-4, the paper's main setting
        "eval.max_steps=200",  # the study's step budget
        "eval.blind_baseline=true",  # the image replaced by a blank frame: what the prior does without seeing
        "eval.video=false",
    ]

    def sweep(name: str, *overrides: str) -> tuple[str, list[str]]:
        return name, [
            str(BIN / "vista-run"),
            "-m",
            "experiment=openvla_8step",
            *common,
            *overrides,
            f"hydra.sweep.dir={out / 'runs' / name}",
        ]

    return [
        ("demonstrations", [str(BIN / "vista-demos"), *data, "demos.per_task=15"]),
        (
            "snapshot",
            [str(BIN / "vista-snapshot"), "init", str(init), "profile=cpu", "model=prismatic_cpu", "data=metaworld_mt50", "seed=0"],
        ),
        # Stage 0 from the random snapshot, then 4 episodes of each training task (172, and as many blind)
        sweep("prior", "run_name=prior", "eval.episodes_per_task=4"),
        # the same Stage 0 artifact (reused by its hash), zero-shot on the held-out tasks
        sweep("held_out", "run_name=prior_held_out", f"eval.tasks={task_list(HELD_OUT)}", "eval.episodes_per_task=10"),
        ("export", [str(BIN / "vista-snapshot"), "export", str(job), str(out / "prior")]),
        ("report", [str(BIN / "vista-report"), str(out / "runs")]),
    ]


PRIOR = Campaign(
    title="pretrain",
    phases=phases,
    results=HERE / "results",
    readmes=(HERE / "README.md",),
    markers={"prior": "## Methods by receding horizon control"},
    default_out="outputs/prior",
)


def main(argv: list[str] | None = None) -> int:
    return run(PRIOR, argv, __doc__)


if __name__ == "__main__":
    sys.exit(main())
