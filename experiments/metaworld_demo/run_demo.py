"""`make demo`: the whole pipeline on two Meta-World tasks in about 20 minutes on 2 CPU cores, resumable.

Scripted demonstrations -> LK tracks -> Stage 0 (shared), fine-tuned from the repository's pretrained prior
(experiments/metaworld_prior/prior) -> Stage 1 -> Stage 2 -> VISTA and OpenVLA-8step at RHC 8-4 and 8-8, with
OpenVLA-8step's blind baseline and visual conditioning recorded at every query -> `vista-report`. It is seed 0
of the study from the prior (experiments/metaworld_study, `make study PRIOR=1`: the same tasks, steps and
episodes), run by vista_exp.campaign: stopped anywhere, the same command finishes it. `--publish` (what `make
demo` passes) puts the generated methods table into README.md and this folder's README.

`--design scratch` is the same from random weights (the tiny model: seed 0 of `make study`); `--design full`
the earlier, larger demo from scratch (four MT10 tasks, the cpu profile's steps, batch 32, 10 episodes per
task; about 40 minutes): `make demo DEMO=scratch|full`. Overrides after `--` reach every vista-run.

Usage: python experiments/metaworld_demo/run_demo.py [--design quick|scratch|full] [--out DIR] [--only PHASE ...]
       [--list] [--publish] [-- KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vista_exp.campaign import Campaign, run

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
BIN = Path(sys.executable).parent

# the study's two tasks, where a blind policy fails (experiments/metaworld_study/README.md: the pilot)
QUICK_TASKS = "[button-press-topdown-v3,window-open-v3]"
PRIOR = ROOT / "experiments" / "metaworld_prior" / "prior"  # make pretrain's snapshot, shipped in the repository
FROM_PRIOR = ["model=prismatic_cpu", f"model.path={PRIOR}"]  # its architecture, its weights
FULL_TASKS = "[reach-v3,drawer-close-v3,button-press-topdown-v3,window-open-v3]"


def quick_phases(out: Path, overrides: list[str], start: list[str] = ()) -> list[tuple[str, list[str]]]:
    """The study's seed-0 runs of OpenVLA-8step (with its blind baseline) and VISTA; start: Stage 0's starting
    point (FROM_PRIOR, or nothing: the tiny model from scratch)."""
    store = out / "store"
    data = [f"data.tasks={QUICK_TASKS}", "data=metaworld_mt10", "data.render_size=128", f"data.path={store}"]
    common = data + [
        *start,
        f"pipeline.artifacts={out / 'artifacts'}",
        "profile=cpu",
        "logger=csv",
        "data.batch_size=16",  # the study's scale: half the cpu profile's 32 on half of the full design's tasks
        "trainer.max_steps=960",  # Stage 0: the cpu profile's 1200 x 0.8, as in the study
        "stage1.max_steps=240",  # a quarter of Stage 0's samples
        "stage2.max_steps=240",  # a quarter of Stage 0's samples, the paper's share
        "eval.episodes_per_task=20",  # 40 episodes per method and RHC setting
        "eval.max_steps=200",
        "eval.record_vc=true",
        *overrides,
    ]

    def sweep(name: str, *args: str) -> tuple[str, list[str]]:
        return name, [str(BIN / "vista-run"), "-m", *args, *common, f"hydra.sweep.dir={out / 'runs' / name}"]

    return [
        ("demonstrations", [str(BIN / "vista-demos"), *data, "demos.per_task=20"]),
        # the baseline's evaluations carry the blind baseline (the image replaced by a blank frame): the
        # learned policy's margin over it is what shows that these tasks need vision
        sweep("openvla_8step", "experiment=openvla_8step", "eval.execute_horizon=4,8", "eval.blind_baseline=true"),
        sweep("vista", "experiment=vista", "eval.execute_horizon=4,8"),
        ("report", [str(BIN / "vista-report"), str(out / "runs")]),
    ]


def full_phases(out: Path, overrides: list[str]) -> list[tuple[str, list[str]]]:
    """Four MT10 tasks at the cpu profile's steps (Stage 0 1200, Stage 1 300, Stage 2 600, batch 32)."""
    store = out / "store"
    data = [f"data.tasks={FULL_TASKS}", "data=metaworld_mt10", "data.render_size=128", f"data.path={store}"]
    methods = [
        str(BIN / "vista-run"),
        "-m",
        "experiment=vista,openvla_8step",
        *data,
        f"pipeline.artifacts={out / 'artifacts'}",
        "profile=cpu",
        "logger=csv",
        "eval.execute_horizon=4,8",
        "eval.episodes_per_task=10",
        "eval.max_steps=200",
        "eval.record_vc=true",
        *overrides,
        f"hydra.sweep.dir={out / 'runs' / 'methods'}",
    ]
    return [
        ("demonstrations", [str(BIN / "vista-demos"), *data, "demos.per_task=20"]),
        ("methods", methods),
        ("report", [str(BIN / "vista-report"), str(out / "runs")]),
    ]


def campaign(design: str, overrides: list[str]) -> Campaign:
    """quick: from the prior, published into the READMEs; scratch and full: their own folders, not published."""
    if design == "quick":
        return Campaign(
            title="demo",
            phases=lambda out: quick_phases(out, overrides, FROM_PRIOR),
            results=HERE / "results",
            readmes=(ROOT / "README.md", HERE / "README.md"),
            markers={"demo": "## Methods by receding horizon control"},
            default_out="outputs/demo",
        )
    phases = {"scratch": lambda out: quick_phases(out, overrides), "full": lambda out: full_phases(out, overrides)}[design]
    return Campaign(
        title=f"demo ({'from scratch' if design == 'scratch' else design})",
        phases=phases,
        results=HERE / f"results-{design}",
        readmes=(),
        markers={},
        default_out=f"outputs/demo-{design}",
    )


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    overrides = argv[argv.index("--") + 1 :] if "--" in argv else []
    argv = argv[: argv.index("--")] if "--" in argv else argv
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument(
        "--design",
        choices=("quick", "scratch", "full"),
        default="quick",
        help="quick: from the prior (about 20 min); scratch: the same from random weights; full: 4 tasks from scratch (about 40)",
    )
    known, _ = pre.parse_known_args(argv)
    return run(campaign(known.design, overrides), argv, __doc__, parents=[pre])


if __name__ == "__main__":
    sys.exit(main())
