"""`make study`: the multi-seed Meta-World study, one phase after another, resumable.

Each phase is one command (the demonstrations, then one `vista-run -m` sweep per group of runs). Every
phase is run again on each invocation: finished stages and evaluations are reused by their hashes and
cost seconds, a cut-off stage resumes from its last checkpoint and a cut-off evaluation from its episodes
file, so a study stopped anywhere (Ctrl-C, a closed session) is finished by running the same command again.
The wall time of every phase is summed over invocations in <out>/phases.json; `vista-report <out>/runs`
turns the runs into the study's tables, the forest plot and the verdicts.

Usage: python experiments/metaworld_study/run_study.py [--out outputs/study] [--only PHASE ...] [--list] [--publish]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from filelock import FileLock

from vista_exp.fileio import atomic_path, read_json, write_json

HERE = Path(__file__).resolve().parent
BIN = Path(sys.executable).parent

# The tasks where vision matters (README: the pilot). Blind success at most a quarter of the policy's and
# at least 40 points below it: button-press-topdown 60% vs 0%, window-open 80% vs 0% kept; drawer-close
# (100% vs 100%) and reach (40% vs 20%) dropped.
TASKS = "[button-press-topdown-v3,window-open-v3]"
SEEDS = "0,1,2"


def phases(out: Path) -> list[tuple[str, list[str]]]:
    """(name, argv) of every phase, in the order they run: all three seeds of the baseline first, so a study
    cut short still pairs what it has."""
    store, artifacts = out / "store", out / "artifacts"
    data = [f"data.tasks={TASKS}", "data=metaworld_mt10", "data.render_size=128", f"data.path={store}"]
    common = data + [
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


MARKERS = {"verdicts": "## The paper's claims", "comparisons": "## The study's own comparisons"}


def section(markdown: str, heading: str) -> str | None:
    """The body of one `## ` section of a report (its text up to the next section), or None."""
    if heading not in markdown:
        return None
    body = markdown.split(heading, 1)[1].split("\n## ", 1)[0]
    return body.strip() + "\n"


def publish(out: Path, dest: Path = HERE / "results", readmes: tuple[Path, ...] = (HERE / "README.md",)) -> None:
    """Copy the generated report, figures and time split into `dest` and put the generated tables into each
    README between its `<!-- NAME:start -->` / `<!-- NAME:end -->` markers (verdicts, comparisons, time; a
    README with only some of the markers gets those): the committed numbers are the code's, never typed in."""
    import shutil

    report = out / "runs" / "report.md"
    if not report.exists():
        print(f"nothing to publish: {report} is missing (the report phase writes it)", file=sys.stderr)
        return
    dest.mkdir(parents=True, exist_ok=True)
    for f in [report, *sorted((out / "runs").glob("*.png")), out / "time.md"]:
        if f.exists():
            with atomic_path(dest / f.name) as tmp:
                shutil.copyfile(f, tmp)
    md = report.read_text()
    blocks = {name: section(md, heading) for name, heading in MARKERS.items()}
    blocks["time"] = (out / "time.md").read_text() if (out / "time.md").exists() else None
    for readme in readmes:
        text = readme.read_text()
        for name, body in blocks.items():
            start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
            if body and start in text and end in text:
                head, rest = text.split(start, 1)
                text = head + start + "\n" + body + end + rest.split(end, 1)[1]
        with atomic_path(readme) as tmp:
            tmp.write_text(text)
    print(f"published: {dest} and the tables in {', '.join(map(str, readmes))}")


STAGE_NAMES = {
    "stage0-sft": "Stage 0 (SFT)",
    "stage0-co_sft": "Co-SFT",
    "stage1-track_dpo": "Stage 1 (track DPO)",
    "stage2-distill": "Stage 2 (distillation; gamma 0 = DPO-then-SFT)",
}


def time_split(out: Path) -> str:
    """The study's wall time by part (Markdown), from phases.json and what the artifacts recorded, and the
    share of work that reuse saved: 1 - (work done once per artifact) / (work every job would have done alone)."""
    times = read_json(out / "phases.json") if (out / "phases.json").exists() else {}
    artifacts = out / "artifacts"
    parts: dict[str, list[float]] = {}
    train = {}
    for summary in sorted(artifacts.glob("stage*/train_summary.json")):
        name = STAGE_NAMES.get("-".join(summary.parent.name.split("-")[:2]), summary.parent.name)
        train[str(summary.parent)] = float(read_json(summary)["train_seconds"])
        parts.setdefault(name, []).append(train[str(summary.parent)])
    wall = {}
    for result in sorted(artifacts.glob("eval-*/results.json")):
        wall[str(result.parent)] = float(read_json(result).get("wall_seconds") or 0.0)
        parts.setdefault("evaluation", []).append(wall[str(result.parent)])
    for summary in sorted((out / "store" / "tracks").glob("*/summary.json")):
        parts[f"tracks ({summary.parent.name})"] = [float(read_json(summary).get("seconds") or 0.0)]
    demand = 0.0
    for result in sorted((out / "runs").glob("*/*/results.json")):
        r = read_json(result)
        demand += sum(train.get(s["artifact"], 0.0) for s in r.get("pipeline", {}).get("stages", []))
        demand += wall.get(r.get("evaluation", ""), 0.0)
    done = sum(train.values()) + sum(wall.values())
    total = sum(v["seconds"] for v in times.values())
    rows = (
        [("demonstrations", [times.get("demonstrations", {}).get("seconds", 0.0)])]
        + sorted((k, v) for k, v in parts.items() if k != "evaluation")
        + [("evaluation", parts.get("evaluation", []))]
    )
    lines = ["| part | runs | minutes |", "|---|---:|---:|"]
    lines += [f"| {name} | {len(v)} | {sum(v) / 60:.1f} |" for name, v in rows if v]
    accounted = sum(sum(v) for _, v in rows)
    if total >= accounted:
        lines += [
            f"| other (process starts, loading, validation, the report) | | {(total - accounted) / 60:.1f} |",
            f"| **total** | | **{total / 60:.1f}** |",
            "",
        ]
    else:  # a phase ran without its time reaching phases.json (its driver was killed outright): the parts bound it
        lines += [
            "| other | | not known |",
            f"| **total** | | **at least {accounted / 60:.1f}** |",
            "",
            f"phases.json holds {total / 60:.1f} min, less than the parts the artifacts recorded: some phase time "
            "was never written there (a driver killed outright cannot record it).",
            "",
        ]
    if times:
        lines += [
            "By phase, summed over sittings (finished: the phase's last invocation ran to its end):",
            "",
            "| phase | invocations | minutes | finished |",
            "|---|---:|---:|---|",
        ]
        lines += [
            f"| {name} | {v['invocations']} | {v['seconds'] / 60:.1f} | {'yes' if v.get('finished') else 'no'} |"
            for name, v in times.items()
        ] + [""]
    if demand:
        lines.append(
            f"Reuse: the jobs' stages and evaluations add up to {demand / 60:.1f} min of training and evaluation; "
            f"each artifact was made once, {done / 60:.1f} min, so reuse saved {100 * (1 - done / demand):.0f}%."
        )
    return "\n".join(lines) + "\n"


STOPPED = (130, 143, -signal.SIGINT, -signal.SIGTERM)


def run_phase(cmd: list[str], env: dict) -> int:
    """Run one phase; SIGINT / SIGTERM to this driver reach the phase (a stage saves a checkpoint at its next
    step, an evaluation keeps its finished episodes), and the driver waits for it to stop."""
    child = subprocess.Popen(cmd, env=env)

    def forward(signum, frame):
        if child.poll() is None:
            child.send_signal(signal.SIGTERM)  # the stage saves at its next step (a Ctrl-C may have reached it too)

    previous = {sig: signal.signal(sig, forward) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return child.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def record_phase(log: Path, name: str, seconds: float, finished: bool) -> None:
    """Add one invocation of a phase to phases.json. An interrupted phase's time counts too: the next
    invocation adds the rest. The file is reread under a lock, so that a `--only report` beside a running
    study adds its entry instead of one driver overwriting the other's from memory."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{log}.lock"):
        times = read_json(log) if log.exists() else {}
        entry = times.get(name, {"seconds": 0.0, "invocations": 0})
        entry.update(seconds=round(entry["seconds"] + seconds, 1), invocations=entry["invocations"] + 1, finished=finished)
        times[name] = entry
        write_json(log, times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="outputs/study", help="the study's folder (store, artifacts, runs, phases.json)")
    parser.add_argument("--only", nargs="*", default=None, help="run only these phases (names as --list prints them)")
    parser.add_argument("--list", action="store_true", help="print the phases and their commands, run nothing")
    parser.add_argument(
        "--publish",
        action="store_true",
        help="copy the report, figures and time split into experiments/metaworld_study/results and "
        "its README's tables (what `make study` does)",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    plan = phases(out)
    names = [n for n, _ in plan]
    unknown = sorted(set(args.only or []) - set(names))
    if unknown:
        print(f"error: unknown phase(s) {', '.join(unknown)}; the phases are: {', '.join(names)}", file=sys.stderr)
        return 2
    if args.list:
        for name, cmd in plan:
            print(f"{name}:\n  {' '.join(cmd)}")
        return 0
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    for name, cmd in plan:
        if args.only is not None and name not in args.only:
            continue
        print(f"== study phase {name} ==", flush=True)
        start = time.monotonic()
        rc = run_phase(cmd, env)
        record_phase(out / "phases.json", name, time.monotonic() - start, finished=rc == 0)
        if rc != 0:
            print(
                f"study phase {name} {'was stopped' if rc in STOPPED else f'failed (exit {rc})'}; run the same command again to resume",
                file=sys.stderr,
            )
            return rc
    split = time_split(out)
    with atomic_path(out / "time.md") as tmp:
        tmp.write_text(split)
    print(split)
    if args.publish:
        publish(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
