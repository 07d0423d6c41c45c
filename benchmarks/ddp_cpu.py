"""Two DDP processes (gloo, on this machine's CPU) against one process at the same global batch: Stage 0 of
the cpu profile's tiny model through vista-train, and whether the two runs end on the same weights.

On a 2-core machine the two processes share the cores, so this measures the cost of the machinery (two
copies of the model, an all-reduce per step), not a speed-up; the GPU check measures the real thing.
Usage: python benchmarks/ddp_cpu.py [--steps 60]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from common import OUT, bench_store, machine, write_section
from safetensors.torch import load_file

BIN = Path(sys.executable).parent


def train(store: Path, out: Path, steps: int, devices: int, threads: int) -> dict:
    cmd = [
        str(BIN / "vista-train"),
        "profile=cpu",
        f"data.path={store}",
        "logger=csv",
        "vc.enabled=false",
        "trainer.progress_bar=none",
        f"trainer.max_steps={steps}",
        f"trainer.val_check_interval={steps}",
        "data.batch_size=16",
        "data.num_workers=0",
        f"threads={threads}",
        f"trainer.devices={devices}",
        f"trainer.strategy={'ddp' if devices > 1 else 'auto'}",
        f"hydra.run.dir={out}",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode:
        sys.exit(proc.stderr[-3000:])
    return json.loads((out / "train_summary.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60)
    args = parser.parse_args()
    store = bench_store(16, 64)
    one = train(store, OUT / "ddp_one", args.steps, 1, 2)
    two = train(store, OUT / "ddp_two", args.steps, 2, 1)  # one thread each: the same two cores
    a, b = (load_file(str(OUT / d / "policy" / "model.safetensors")) for d in ("ddp_one", "ddp_two"))
    worst = max((a[k] - b[k]).abs().max().item() for k in a)
    s1, s2 = one["train_seconds"] / one["steps"], two["train_seconds"] / two["steps"]
    write_section(
        "ddp_cpu",
        "\n".join(
            [
                "## DDP on the CPU (`benchmarks/ddp_cpu.py`)\n",
                f"{machine()}; Stage 0, cpu profile's tiny model at 64 px, global batch 16, {args.steps} steps, no validation.\n",
                "| run | per-device batch | step (s) | ratio |",
                "|---|---|---|---|",
                f"| 1 process, 2 threads | 16 | {s1:.3f} | 1.00 |",
                f"| 2 DDP processes (gloo), 1 thread each | 8 | {s2:.3f} | {s2 / s1:.2f} |",
                f"\nLargest weight difference after {args.steps} steps: {worst:.2e} (same global batches, float32 reduction order).\n",
            ]
        ),
    )


if __name__ == "__main__":
    main()
