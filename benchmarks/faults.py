"""The fault suite (`make faults`): seeded kill trials and the bad-input catalogue, as tables.

Kill trials: each command runs once uninterrupted (the reference), then again with SIGKILL or SIGTERM sent at
a seeded random point, then is re-run until it finishes; the table says whether the re-run resumed, reused
finished work, ended equal to the reference, and how much work was lost (stage steps re-done). Points:
vista-demos, vista-annotate, each stage of vista-run, evaluation, a 2-job multirun, and two identical runs
started together on one artifact store (one trains, the other waits and reuses).

The bad inputs (the validation catalogue, a planted checkpoint, the hostile inputs) are benchmarks/bad_inputs.py.

Usage: MUJOCO_GL=egl python benchmarks/faults.py [--trials 20] [--seed 0]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

from common import OUT, machine, write_section

BIN = Path(sys.executable).parent
ENV = {**os.environ, "WANDB_MODE": "offline", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
TASKS = "[reach-v3,drawer-close-v3]"
STEPS = 24


def demos_args(store: Path) -> list[str]:
    return [
        "vista-demos",
        "data=metaworld_mt10",
        f"data.tasks={TASKS}",
        "data.render_size=64",
        "demos.per_task=4",
        "demos.block=2",
        "demos.workers=2",
        f"data.path={store}",
        f"hydra.run.dir={store.parent / 'demos-log'}",
    ]


def annotate_args(store: Path) -> list[str]:
    return [
        "vista-annotate",
        "data=metaworld_mt10",
        f"data.path={store}",
        "data.render_size=64",
        "tracks.workers=2",
        f"hydra.run.dir={store.parent / 'annotate-log'}",
    ]


def run_args(store: Path, artifacts: Path, job: Path, *extra: str, evaluate: bool = False) -> list[str]:
    """vista-run's arguments; a "-m" in extra goes first (Hydra reads the flags before the overrides)."""
    flags = [e for e in extra if e == "-m"]
    extra = tuple(e for e in extra if e != "-m")
    return [
        "vista-run",
        *flags,
        "profile=smoke",
        "data=metaworld_mt10",
        f"data.tasks={TASKS}",
        "data.render_size=64",
        f"data.path={store}",
        f"pipeline.artifacts={artifacts}",
        f"pipeline.evaluate={str(evaluate).lower()}",
        "logger=csv",
        "logger.csv.flush_every_n_steps=1",
        "vc.enabled=false",
        *[f"stage{i}.max_steps={STEPS}" for i in range(3)],
        *[f"stage{i}.checkpoint_every=4" for i in range(3)],
        "eval.episodes_per_task=3",
        "eval.max_steps=40",
        "eval.num_envs=2",
        f"hydra.run.dir={job}",
        f"hydra.sweep.dir={job}",
        *extra,
    ]


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    # a session of its own: a trial that hangs is ended with everything it started
    return subprocess.Popen(
        [str(BIN / args[0]), *args[1:]],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
        start_new_session=True,
    )


def finish(args: list[str], cwd: Path, timeout: float = 1200) -> tuple[int, str]:
    proc = start(args, cwd)
    out, _ = proc.communicate(timeout=timeout)
    return proc.returncode, out


def digest(paths: list[Path]) -> str:
    """A hash of the files that carry results (weights, shards' actions, track arrays, episode lines)."""
    h = hashlib.sha256()
    for path in sorted(paths):
        h.update(path.name.encode())
        if path.suffix == ".jsonl":  # episode lines: the timings differ run to run, the outcomes must not
            for line in path.read_text().splitlines():
                row = json.loads(line)
                h.update(json.dumps([row["task"], row["seed"], row["success"], row["steps"], row.get("actions")]).encode())
        elif path.suffix == ".hdf5":
            import h5py

            with h5py.File(path, "r") as f:
                for key in sorted(f["data"].keys()):
                    h.update(f["data"][key]["actions"][()].tobytes())
        else:
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def outputs(kind: str, root: Path) -> list[Path]:
    if kind == "demos":
        return list((root / "store").glob("*.hdf5"))
    if kind == "annotate":
        return [p for p in (root / "store" / "tracks").rglob("*.npz")]
    if kind == "eval":
        return list((root / "artifacts").glob("eval-*/episodes.jsonl"))
    return list((root / "artifacts").glob("stage*/policy/model.safetensors"))


def when_ready(kind: str, root: Path, target: str | None):
    """The moment from which a kill is a mid-work kill: a stage's first checkpoint, an evaluation's first episode."""
    if kind == "stage":
        return lambda: bool(list((root / "artifacts").glob(f".{target}-*.staging/checkpoints/last.ckpt")))
    if kind == "eval":
        return lambda: (
            any(p.stat().st_size for p in (root / "artifacts").glob(".eval-*/episodes.jsonl"))
            or any(p.stat().st_size for p in (root / "artifacts").glob("eval-*/episodes.jsonl"))
        )
    return lambda: True


def trial(name: str, kind: str, args_for, root: Path, sig: int, delay: float, target: str | None, reference: str) -> dict:
    """Kill `args_for(root)` `delay` s after it is ready, re-run it to the end, compare with the reference."""
    root.mkdir(parents=True, exist_ok=True)
    prepare(kind, root)
    proc = start(args_for(root), root)
    ready, began = when_ready(kind, root, target), time.monotonic()
    while not ready() and proc.poll() is None and time.monotonic() - began < 600:
        time.sleep(0.02)
    time.sleep(delay)
    killed = proc.poll() is None
    if killed:
        proc.send_signal(sig)
    try:
        proc.communicate(timeout=600)  # returns when every process holding its output has ended
    except subprocess.TimeoutExpired:  # a hang: something it started outlived it (or it ignored the signal)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {
            "point": name,
            "signal": signal.Signals(sig).name,
            "killed": killed,
            "exit": "hung 600 s",
            "resumed": False,
            "reused": False,
            "equal": False,
            "rerun exit": "-",
            "lost": "-",
        }
    reached = {
        p.parent.parent.name.split("-")[0].lstrip("."): last_logged_step(p)
        for p in (root / "artifacts").glob(".stage*.staging/csv/metrics.csv")
    }
    code, out = finish(args_for(root), root)
    lost = []
    for summary in (root / "artifacts").glob("stage*/train_summary.json"):
        s = json.loads(summary.read_text())
        key = summary.parent.name.split("-")[0]
        if s.get("resumed_from_step") is not None and key in reached:
            lost.append(max(0, reached[key] + 1 - s["resumed_from_step"]))
    row = {
        "point": name,
        "signal": signal.Signals(sig).name,
        "killed": killed,
        "exit": proc.returncode,
        "resumed": resumed(kind, out),
        "reused": reused(kind, out),
        "equal": code == 0 and digest(outputs(kind, root)) == reference,
        "rerun exit": code,
        "lost": ", ".join(f"{n} steps" for n in lost) or "-",
    }
    return row


def resumed(kind: str, out: str) -> bool:
    """Whether the re-run picked up the killed run's unfinished work (a stage's checkpoint, an evaluation's episodes)."""
    return "resumed at step" in out or "evaluation: resumed after" in out


def reused(kind: str, out: str) -> bool:
    """Whether the re-run kept work the killed run had finished (shards, annotated episodes, stages)."""
    found = re.search(r"(\d+) shard\(s\) already written|(\d+) episode\(s\) already annotated", out)
    return bool(found and int(found.group(1) or found.group(2))) or "): reused" in out or "evaluation: reused" in out


def last_logged_step(metrics: Path) -> int:
    """The last step a killed stage logged (metrics.csv is flushed every step in these runs; Lightning counts from 0)."""
    import csv

    with open(metrics) as f:
        steps = [int(row["step"]) for row in csv.DictReader(f) if row.get("step")]
    return max(steps, default=-1)


def prepare(kind: str, root: Path) -> None:
    """Give a trial folder what its command reads (a shared store with tracks, for the stages and evaluation)."""
    if kind in ("stage", "eval", "multirun", "concurrent") and not (root / "store").exists():
        shutil.copytree(OUT / "faults" / "base" / "store", root / "store")
    if kind == "annotate" and not (root / "store").exists():
        shutil.copytree(OUT / "faults" / "base" / "store", root / "store", ignore=shutil.ignore_patterns("tracks"))


def concurrent(root: Path, reference: str) -> dict:
    root.mkdir(parents=True, exist_ok=True)
    prepare("concurrent", root)
    procs = [start(run_args(root / "store", root / "artifacts", root / f"job{i}"), root) for i in range(2)]
    outs = [p.communicate(timeout=1200)[0] for p in procs]
    trained = sum(o.count("training stage0") for o in outs)
    return {
        "point": "two identical runs at once",
        "signal": "-",
        "killed": False,
        "exit": max(p.returncode for p in procs),
        "resumed": False,
        "reused": trained == 1,
        "equal": digest(outputs("stage", root)) == reference,
        "rerun exit": "-",
        "lost": f"stage0 trained {trained}x",
    }


def base_run(base: Path) -> Path:
    """Demonstrations, tracks, the three stages and an evaluation, uninterrupted: the reference (and the store,
    artifacts and policy that bad-input cases start from)."""
    base.mkdir(parents=True)
    for args in (
        demos_args(base / "store"),
        annotate_args(base / "store"),
        run_args(base / "store", base / "artifacts", base / "job", evaluate=True),
    ):
        code, out = finish(args, base)
        assert code == 0, out[-3000:]
    return base


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    shutil.rmtree(OUT / "faults", ignore_errors=True)
    started = time.perf_counter()
    base = base_run(OUT / "faults" / "base")
    refs = {kind: digest(outputs(kind, base)) for kind in ("demos", "annotate", "stage", "eval")}
    points = [
        ("vista-demos", "demos", lambda r: demos_args(r / "store"), None),
        ("vista-annotate", "annotate", lambda r: annotate_args(r / "store"), None),
        *[
            (f"vista-run {k}", "stage", lambda r: run_args(r / "store", r / "artifacts", r / "job"), k)
            for k in ("stage0", "stage1", "stage2")
        ],
        ("evaluation", "eval", lambda r: run_args(r / "store", r / "artifacts", r / "job", evaluate=True), None),
        (
            "2-job multirun",
            "stage",
            lambda r: run_args(r / "store", r / "artifacts", r / "job", "-m", "eval.execute_horizon=4,8"),
            "stage1",
        ),
    ]
    rows = []
    for n in range(args.trials):
        name, kind, args_for, target = points[n % len(points)]
        sig = rng.choice([signal.SIGKILL, signal.SIGTERM])
        row = trial(name, kind, args_for, OUT / "faults" / f"trial{n}", sig, rng.uniform(0.0, 2.0), target, refs[kind])
        rows.append(row)
        print(row, flush=True)
    rows.append(concurrent(OUT / "faults" / "concurrent", refs["stage"]))
    minutes = (time.perf_counter() - started) / 60
    keys = ["point", "signal", "killed", "exit", "resumed", "reused", "equal", "rerun exit", "lost"]
    table = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    table += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows]
    equal = sum(r["equal"] for r in rows)
    write_section(
        "faults",
        "\n".join(
            [
                f"## Fault suite (`MUJOCO_GL=egl python benchmarks/faults.py --trials {args.trials} --seed {args.seed}`)\n",
                f"{machine()}; {minutes:.0f} minutes. Kill trials: {equal}/{len(rows)} ended equal to the uninterrupted run "
                f"(weights, shards' actions, track arrays and episode outcomes hashed).\n",
                *table,
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
