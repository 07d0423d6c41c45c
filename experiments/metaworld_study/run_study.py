"""`make study`: the multi-seed Meta-World study, one phase after another, resumable.

Each phase is one command (the demonstrations, then one `vista-run -m` sweep per group of runs), run by
vista_exp.campaign: a study stopped anywhere is finished by running the same command again, and the wall
time of every phase is summed over invocations in <out>/phases.json. `vista-report <out>/runs` turns the
runs into the study's tables, the forest plot and the verdicts.

The starting point of Stage 0 is the study's other axis: from scratch on the cpu profile's tiny model (the
default), from scratch on the prior's architecture (`--model prismatic_cpu`), or fine-tuned from the
pretrained prior (`--prior outputs/prior/prior`, which `make pretrain` writes). Each has its own folder,
results and README tables; everything else (seeds, tasks, methods, steps, episodes) is the same. Every
--publish also puts the published starting points side by side (`vista-report --compare` of their
summary.json files) into results-compare/ and the README.

Usage: python experiments/metaworld_study/run_study.py [--prior SNAPSHOT | --model NAME] [--out DIR] [--only PHASE ...]
       [--list] [--publish]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from vista_exp.campaign import Campaign, run, section, splice_into

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent

# The tasks where vision matters (README: the pilot). Blind success at most a quarter of the policy's and
# at least 40 points below it: button-press-topdown 60% vs 0%, window-open 80% vs 0% kept; drawer-close
# (100% vs 100%) and reach (40% vs 20%) dropped.
TASKS = "[button-press-topdown-v3,window-open-v3]"
SEEDS = "0,1,2"


def start_overrides(prior: str | None, model: str | None) -> list[str]:
    """Stage 0's starting point: the prior snapshot (on its architecture), another backbone from scratch, or
    the config's own (the tiny model, from scratch)."""
    if prior:
        return ["model=prismatic_cpu", f"model.path={Path(prior).resolve()}"]
    return [f"model={model}"] if model else []


def phases(out: Path, start: list[str] = ()) -> list[tuple[str, list[str]]]:
    """(name, argv) of every phase, in the order they run: all three seeds of the baseline first, so a study
    cut short still pairs what it has. start: start_overrides()."""
    store, artifacts = out / "store", out / "artifacts"
    data = [f"data.tasks={TASKS}", "data=metaworld_mt10", "data.render_size=128", f"data.path={store}"]
    common = data + [
        *start,
        f"pipeline.artifacts={artifacts}",
        "profile=cpu",
        "logger=csv",
        "data.batch_size=16",  # Stages 0 and 2 and Co-SFT (Stage 1 is 16 already): half of make demo's
        # 32 on half its tasks, the same samples per task per step
        # the cpu profile's steps x 0.8, every ratio kept (training is compute-bound, so the steps are the budget:
        # 1200 / 300 / 300 took 163-178 min, over the 150-minute goal); Co-SFT follows at 5/3 of Stage 0 (1600)
        "trainer.max_steps=960",  # Stage 0
        "stage1.max_steps=240",  # Stage 1 at a quarter of Stage 0's samples, twice the paper's share (60K
        # steps of 16 against 60K of 128): its adapter moves little in fewer
        "stage2.max_steps=240",  # Stage 2 sees a quarter of Stage 0's samples, as in the paper (20K steps of
        # 96 against 60K of 128)
        "eval.episodes_per_task=20",
        "eval.max_steps=200",
        "eval.record_vc=true",
        "eval.video=false",  # no rollout videos: the study is read from its tables
    ]

    def sweep(name: str, *overrides: str) -> tuple[str, list[str]]:
        return name, [str(BIN / "vista-run"), "-m", *overrides, *common, f"hydra.sweep.dir={out / 'runs' / name}"]

    return [
        (
            "demonstrations",
            [str(BIN / "vista-demos"), *data, "demos.per_task=20", "demos.oracle=true"],
        ),  # exact tracks for the sim_oracle runs need the simulator state
        sweep("openvla_8step", f"seed={SEEDS}", "experiment=openvla_8step", "eval.execute_horizon=4,8", "eval.blind_baseline=true"),
        # VISTA and DPO-then-SFT (they share Stage 1) before Co-SFT, the most expensive single run (1600 steps):
        # a study cut short has the paper's headline comparison over every seed first
        sweep("methods", f"seed={SEEDS}", "experiment=vista,dpo_then_sft", "eval.execute_horizon=4,8"),
        sweep("co_sft", f"seed={SEEDS}", "experiment=co_sft", "eval.execute_horizon=4,8"),
        # one seed, RHC 8-4 (the paper's main setting), against VISTA's own seed-0 runs above
        sweep("gamma", "seed=0", "experiment=vista", "stage2.gamma=0.01,1", "eval.execute_horizon=4"),
        sweep("distill_l2", "seed=0", "experiment=vista", "distill_loss=l2", "eval.execute_horizon=4"),
        sweep("stage1_lm_only", "seed=0", "experiment=vista", "model/lora@stage1.lora=lm_only", "eval.execute_horizon=4"),
        sweep("sim_oracle", "seed=0", "experiment=vista", "tracker=sim_oracle", "eval.execute_horizon=4"),
        ("report", [str(BIN / "vista-report"), str(out / "runs")]),
    ]


# The starting points in the side-by-side tables, the reference first: every other column is compared with
# it. From scratch on the prior's architecture isolates the prior; the tiny model's column then shows what
# the architecture alone changes.
STARTS = (
    ("from scratch, prismatic_cpu", "results-prismatic_cpu"),
    ("from scratch, tiny", "results"),
    ("from the prior", "results-prior"),
)
SIDE_BY_SIDE = {"side_by_side_claims": "## The paper's claims, side by side", "side_by_side_premise": "## The premise, side by side"}


def publish_comparison(here: Path = HERE) -> Path | None:
    """The published starting points (those with a results*/summary.json) side by side, in results-compare/
    and between the README's side_by_side markers; nothing while fewer than two are published."""
    from vista_exp.report.compare import write_comparison

    pairs = [(label, here / folder / "summary.json") for label, folder in STARTS if (here / folder / "summary.json").exists()]
    if len(pairs) < 2:
        print(f"side by side: {len(pairs)} starting point(s) published, the comparison needs two")
        return None
    written = write_comparison(pairs, here / "results-compare")
    md = written.read_text()
    splice_into([here / "README.md"], {name: section(md, heading) for name, heading in SIDE_BY_SIDE.items()})
    return written


STUDY = Campaign(
    title="study",
    phases=phases,
    results=HERE / "results",
    readmes=(HERE / "README.md",),
    markers={"verdicts": "## The paper's claims", "comparisons": "## The study's own comparisons"},
    default_out="outputs/study",
    after_publish=publish_comparison,
)


def campaign(prior: str | None, model: str | None) -> Campaign:
    """The study from one starting point (its own folder, results and README markers; the default is STUDY)."""
    if not prior and not model:
        return STUDY
    label = "prior" if prior else model
    return Campaign(
        title=f"study ({'from the prior' if prior else f'{model} from scratch'})",
        phases=lambda out: phases(out, start_overrides(prior, model)),
        results=HERE / f"results-{label}",
        readmes=STUDY.readmes,
        markers={f"{name}_{label}": heading for name, heading in STUDY.markers.items()},
        default_out=f"outputs/study-{label}",
        time_marker=f"time_{label}",
        after_publish=publish_comparison,
    )


def main(argv: list[str] | None = None) -> int:
    start = argparse.ArgumentParser(add_help=False)
    where = start.add_mutually_exclusive_group()
    where.add_argument("--prior", help="fine-tune Stage 0 from this snapshot (make pretrain: outputs/prior/prior)")
    where.add_argument("--model", help="train Stage 0 from scratch on this model config instead (e.g. prismatic_cpu)")
    known, _ = start.parse_known_args(argv)
    if known.prior and not Path(known.prior, "config.json").is_file():
        print(f"error: no snapshot at '{known.prior}'; make it first: make pretrain (it writes outputs/prior/prior)", file=sys.stderr)
        return 2
    return run(campaign(known.prior, known.model), argv, __doc__, parents=[start])


if __name__ == "__main__":
    sys.exit(main())
