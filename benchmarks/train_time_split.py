"""Where a stage's training time goes: `vista-train` on the cpu profile with Lightning's SimpleProfiler
(trainer.profiler=simple), its report split into the forward, backward, optimizer, waiting for data, validation,
the VC measurement at each validation and the mid-stage checkpoints.

It answers which settings would shorten training without changing what is trained: validation, VC, checkpoints
and data loading do not touch the weights, the forward/backward/optimizer work does (fewer steps, a smaller batch
or image change the result). The run keeps the cpu profile's proportions: one validation (with VC on 16 frames)
per 400 steps and a checkpoint per 200, as in `make demo`'s Stage 0 (1200 steps). The store is generated
(128 px frames, as `make demo` renders; the model reads 64 px).
Usage: python benchmarks/train_time_split.py [--steps 400] [--batch 32]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

from common import OUT, bench_store, machine, write_section

BIN = Path(sys.executable).parent


def profiler_rows(report: Path) -> dict[str, float]:
    """SimpleProfiler's report -> {action: total seconds}."""
    rows = {}
    for line in report.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and re.fullmatch(r"[\d.e+-]+", cells[3]):
            rows[cells[0]] = float(cells[3])
    return rows


def total(rows: dict[str, float], pattern: str) -> float:
    return sum(v for k, v in rows.items() if re.search(pattern, k))


def split(rows: dict[str, float]) -> list[tuple[str, float, bool]]:
    """(part, seconds, changes the weights) in the order shown; the parts add up to the profiler's Total."""
    forward = total(rows, r"^\[Strategy\].*\.training_step$")
    backward = total(rows, r"^\[Strategy\].*\.backward$")
    clipping = total(rows, r"\.configure_gradient_clipping$")
    # Lightning's optimizer_step runs the closure (forward, backward, clipping) inside it
    optimizer = total(rows, r"^\[LightningModule\].*\.optimizer_step$") - forward - backward - clipping
    data = total(rows, r"train_dataloader_next$")
    validation = total(rows, r"^\[Strategy\].*\.validation_step$") + total(rows, r"val_next$")
    vc = total(rows, r"^\[Callback\]VisualConditioningCallback\.")
    checkpoints = total(rows, r"^\[Callback\]StageCheckpoints\.")
    parts = [
        ("forward", forward, True),
        ("backward", backward, True),
        ("gradient clipping", clipping, True),
        ("optimizer step (Adam, learning-rate schedule)", optimizer, True),
        ("waiting for data", data, False),
        ("validation passes", validation, False),
        ("VC measurement at each validation", vc, False),
        ("mid-stage checkpoints", checkpoints, False),
    ]
    rest = rows["Total"] - sum(p[1] for p in parts)
    return parts + [("the rest (Lightning's loop, logging, start and end of fit)", rest, False)]


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--batch", type=int, default=32, help="samples per step (the cpu profile's, as in make demo)")
    args = p.parse_args()
    store = bench_store(64, 128)
    run_dir = OUT / "train_time_split"
    shutil.rmtree(run_dir, ignore_errors=True)  # a checkpoint left by a cut-off run would resume it and time less
    cmd = [
        str(BIN / "vista-train"),
        "profile=cpu",
        "logger=csv",
        f"data.path={store}",
        f"data.batch_size={args.batch}",
        f"trainer.max_steps={args.steps}",
        "stage.checkpoint_every=200",  # as vista-run's stage0 on the cpu profile
        "trainer.profiler=simple",
        "trainer.progress_bar=none",
        f"hydra.run.dir={run_dir}",
    ]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True)
    rows = profiler_rows(run_dir / "fit-profile.txt")
    parts = split(rows)
    whole = rows["Total"]
    kept = sum(s for _, s, changes in parts if not changes)
    lines = [
        f"## Training time split (`python benchmarks/train_time_split.py --steps {args.steps} --batch {args.batch}`)",
        "",
        f"{machine()}; `vista-train profile=cpu` (tiny model at 64 px, Stage 0 SFT, batch {args.batch}, {args.steps} steps, "
        "validation with VC every 400 steps, a checkpoint every 200) with trainer.profiler=simple (Lightning's "
        f"SimpleProfiler); fit took {whole:.0f} s.",
        "",
        "| part | seconds | share | changes the weights |",
        "|---|---:|---:|---|",
    ]
    lines += [f"| {name} | {s:.1f} | {100 * s / whole:.1f}% | {'yes' if changes else 'no'} |" for name, s, changes in parts]
    lines += [
        "",
        f"Everything that leaves the trained weights unchanged is {100 * kept / whole:.1f}% of the stage: no setting "
        "that keeps the result can take more than that off training.",
    ]
    write_section("train_time_split", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
