"""A campaign: named phases (one command each) run one after another, resumable, timed, then published.

`make demo` and `make study` are campaigns (experiments/metaworld_demo/run_demo.py,
experiments/metaworld_study/run_study.py): each declares its phases and where its tables go, and this module
runs them. Every phase is run again on each invocation: finished stages and evaluations are reused by their
hashes and cost seconds, a cut-off stage resumes from its last checkpoint and a cut-off evaluation from its
episodes file, so a campaign stopped anywhere (Ctrl-C, a closed session) is finished by running the same
command again. The wall time of every phase is summed over invocations in <out>/phases.json; the last phase
(`vista-report <out>/runs`) turns the runs into the tables and figures, and `--publish` copies them into the
experiment's folder and splices the tables into its READMEs, so every committed number is the code's.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from filelock import FileLock

from vista_exp.fileio import atomic_path, read_json, write_json

Phase = tuple[str, list[str]]  # (name, argv)


@dataclass(frozen=True)
class Campaign:
    """What one experiment's driver declares; `run(campaign)` does the rest."""

    title: str  # how messages name it ("study", "demo")
    phases: Callable[[Path], list[Phase]]  # <out> -> every phase in the order it runs
    results: Path  # where --publish copies the report, its figures and the time split
    readmes: tuple[Path, ...]  # where --publish splices the tables between <!-- NAME:start/end --> markers
    markers: Mapping[str, str]  # marker NAME -> the report's `## ` heading whose section goes there
    default_out: str  # the campaign's folder (store, artifacts, runs, phases.json) unless --out says otherwise
    time_marker: str = "time"  # the marker NAME the time split goes between (two campaigns sharing a README differ)
    after_publish: Callable[[], object] | None = None  # run after --publish: what spans campaigns (a comparison)


def section(markdown: str, heading: str) -> str | None:
    """The body of one `## ` section of a report (its text up to the next section), or None."""
    if heading not in markdown:
        return None
    body = markdown.split(heading, 1)[1].split("\n## ", 1)[0]
    return body.strip() + "\n"


def splice(text: str, blocks: Mapping[str, str | None]) -> str:
    """`text` with each block put between its `<!-- NAME:start -->` / `<!-- NAME:end -->` markers (a block
    that is None, or whose markers the text lacks, changes nothing)."""
    for name, body in blocks.items():
        start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
        if body and start in text and end in text:
            head, rest = text.split(start, 1)
            text = head + start + "\n" + body + end + rest.split(end, 1)[1]
    return text


def splice_into(readmes: Sequence[Path], blocks: Mapping[str, str | None]) -> None:
    """splice() each README in place, atomically."""
    for readme in readmes:
        text = splice(readme.read_text(), blocks)
        with atomic_path(readme) as tmp:
            tmp.write_text(text)


def publish(out: Path, dest: Path, readmes: Sequence[Path], markers: Mapping[str, str], time_marker: str = "time") -> None:
    """Copy the generated report, its summary.json, the figures and the time split into `dest` and put the generated tables into each
    README between its markers (a README with only some of the markers gets those)."""
    report = out / "runs" / "report.md"
    if not report.exists():
        print(f"nothing to publish: {report} is missing (the report phase writes it)", file=sys.stderr)
        return
    dest.mkdir(parents=True, exist_ok=True)
    for f in [report, out / "runs" / "summary.json", *sorted((out / "runs").glob("*.png")), out / "time.md"]:
        if f.exists():
            with atomic_path(dest / f.name) as tmp:
                shutil.copyfile(f, tmp)
    md = report.read_text()
    blocks = {name: section(md, heading) for name, heading in markers.items()}
    blocks[time_marker] = (out / "time.md").read_text() if (out / "time.md").exists() else None
    splice_into(readmes, blocks)
    print(f"published: {dest} and the tables in {', '.join(map(str, readmes))}")


STAGE_NAMES = {
    "stage0-sft": "Stage 0 (SFT)",
    "stage0-co_sft": "Co-SFT",
    "stage1-track_dpo": "Stage 1 (track DPO)",
    "stage2-distill": "Stage 2 (distillation; gamma 0 = DPO-then-SFT)",
}


def time_split(out: Path) -> str:
    """The campaign's wall time by part (Markdown), from phases.json and what the artifacts recorded, and the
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
    campaign adds its entry instead of one driver overwriting the other's from memory."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(f"{log}.lock"):
        times = read_json(log) if log.exists() else {}
        entry = times.get(name, {"seconds": 0.0, "invocations": 0})
        entry.update(seconds=round(entry["seconds"] + seconds, 1), invocations=entry["invocations"] + 1, finished=finished)
        times[name] = entry
        write_json(log, times)


def run(
    campaign: Campaign, argv: list[str] | None = None, description: str | None = None, parents: Sequence[argparse.ArgumentParser] = ()
) -> int:
    """The driver's command line: run the phases (or --only some, or --list them), then the time split, then
    --publish. `parents`: the driver's own options (already read by it; listed by --help, accepted here).
    Returns the exit code: 0, 2 for an unknown phase, else the failed or stopped phase's."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter, parents=list(parents))
    parser.add_argument("--out", default=campaign.default_out, help=f"the {campaign.title}'s folder (store, artifacts, runs, phases.json)")
    parser.add_argument("--only", nargs="*", default=None, help="run only these phases (names as --list prints them)")
    parser.add_argument("--list", action="store_true", help="print the phases and their commands, run nothing")
    parser.add_argument(
        "--publish",
        action="store_true",
        help=f"copy the report, figures and time split into {campaign.results} and splice its tables into the READMEs",
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    plan = campaign.phases(out)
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
        print(f"== {campaign.title} phase {name} ==", flush=True)
        start = time.monotonic()
        rc = run_phase(cmd, env)
        record_phase(out / "phases.json", name, time.monotonic() - start, finished=rc == 0)
        if rc != 0:
            print(
                f"{campaign.title} phase {name} {'was stopped' if rc in STOPPED else f'failed (exit {rc})'}; "
                "run the same command again to resume",
                file=sys.stderr,
            )
            return rc
    split = time_split(out)
    with atomic_path(out / "time.md") as tmp:
        tmp.write_text(split)
    print(split)
    if args.publish:
        publish(out, campaign.results, campaign.readmes, campaign.markers, campaign.time_marker)
        if campaign.after_publish:
            campaign.after_publish()
    return 0
