"""`make pretrain`: the project's own pretrained tiny VLA, multi-task Stage 0 on Meta-World MT50, resumable.

Scripted demonstrations of the 43 training tasks (split.yaml: MT50 minus the study's tasks and the held-out
ones) -> a random snapshot of OpenVLA's architecture at the cpu profile's size in the released layout
(`vista-snapshot init`, its vocabulary every MT50 prompt) -> multi-task Stage 0 SFT from it, H = 8 chunks,
evaluated on the training tasks with the blind baseline -> the same policy on the held-out tasks, zero-shot ->
the trained policy as a snapshot in the released layout, with its dataset_statistics.json (`vista-snapshot
export`: outputs/prior/prior; any stage starts from it with model=prismatic_cpu model.path=...) -> report.

Run by vista_exp.campaign: stopped anywhere, the same command finishes it; --publish puts the generated table
into this folder's README and copies the snapshot to prior/ here.

--check-first-steps trains the prior's Stage 0 again for its first 50 steps (the prior phase's command, its own
artifact folder, no evaluation) and compares the weights' SHA-256 with first_steps.json here (--record writes
it); it needs the demonstrations (the phase is run first if they are missing).

Usage: python experiments/metaworld_prior/run_pretrain.py [--out outputs/prior] [--only PHASE ...] [--list] [--publish]
       python experiments/metaworld_prior/run_pretrain.py --check-first-steps [--record] [--out outputs/prior]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

from omegaconf import OmegaConf

from vista_exp.campaign import Campaign, run
from vista_exp.envs.metaworld_env import SUITES
from vista_exp.fileio import atomic_path, read_json, write_json

HERE = Path(__file__).resolve().parent
SHIPPED = HERE / "prior"  # the published snapshot (about 20 MB): model=prismatic_cpu model.path=experiments/metaworld_prior/prior
RECORD = HERE / "first_steps.json"  # the first 50 steps' weights digest and the shipped snapshot's file digests
FIRST_STEPS = 50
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


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def recorded() -> dict:
    """first_steps.json here, or nothing yet."""
    return read_json(RECORD) if RECORD.exists() else {}


def snapshot_digests(folder: Path) -> dict[str, str]:
    return {f.name: sha256(f) for f in sorted(folder.iterdir()) if f.is_file()}


def ship(out: Path) -> None:
    """Copy the exported snapshot to prior/ here (replacing the copy there) and record its file digests; copy the
    two evaluations' per-task tables into results/ beside the report."""
    for name in ("prior", "held_out"):
        table = out / "runs" / name / "0" / "results.md"
        if table.exists():
            with atomic_path(PRIOR.results / f"{name}_tasks.md") as tmp:
                shutil.copyfile(table, tmp)
    snapshot = out / "prior"
    if not (snapshot / "config.json").is_file():
        print(f"nothing to ship: {snapshot} is missing (the export phase writes it)", file=sys.stderr)
        return
    with atomic_path(SHIPPED, is_dir=True) as tmp:
        for f in sorted(snapshot.iterdir()):
            shutil.copyfile(f, tmp / f.name)
    write_json(RECORD, {**recorded(), "snapshot": snapshot_digests(SHIPPED)})
    print(f"shipped: {SHIPPED} ({sum(f.stat().st_size for f in SHIPPED.iterdir()) / 1e6:.1f} MB)")


def check_first_steps(out: Path, record: bool) -> int:
    """Train the prior's first FIRST_STEPS steps again; 0 when the weights are the recorded ones bit for bit."""
    plan = dict(phases(out))
    if not (out / "store" / "stats.json").exists() or not (out / "init" / "config.json").exists():
        for name in ("demonstrations", "snapshot"):
            if subprocess.call(plan[name]) != 0:
                return 1
    check = out / "first_steps"
    argv = plan["prior"][:-1] + [
        f"trainer.max_steps={FIRST_STEPS}",  # a constant learning rate: the first steps of the long run
        "pipeline.evaluate=false",
        f"pipeline.artifacts={check / 'artifacts'}",
        f"hydra.sweep.dir={check / 'runs'}",
    ]
    if subprocess.call(argv) != 0:
        return 1
    digest = sha256(Path(read_json(check / "runs" / "0" / "pipeline.json")["policy"]) / "model.safetensors")
    if record:
        write_json(RECORD, {**recorded(), "steps": FIRST_STEPS, "weights_sha256": digest})
        print(f"recorded the first {FIRST_STEPS} steps' weights, sha256 {digest}, in {RECORD}")
        return 0
    want = recorded().get("weights_sha256")
    print(json.dumps({"steps": FIRST_STEPS, "weights_sha256": digest, "recorded": want, "same": digest == want}))
    return 0 if digest == want else 1


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    own = argparse.ArgumentParser(add_help=False)
    own.add_argument("--check-first-steps", action="store_true", help=f"train the first {FIRST_STEPS} steps again and compare")
    own.add_argument("--record", action="store_true", help="with --check-first-steps: write the digest instead of comparing")
    known, rest = own.parse_known_args(argv)
    out = Path(_out_only(rest).out)
    if known.check_first_steps:
        return check_first_steps(out, known.record)
    code = run(PRIOR, argv, __doc__, parents=[own])
    if code == 0 and "--publish" in argv:
        ship(out)
    return code


def _out_only(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--out", default=PRIOR.default_out)
    return parser.parse_known_args(argv)[0]


if __name__ == "__main__":
    sys.exit(main())
