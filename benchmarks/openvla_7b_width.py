"""OpenVLA-7B's width trained on the CPU: `model=openvla_7b_random model.text.num_layers=2` (both towers and the
projector at full size, Llama-2 7B's embeddings, width and LM head, 2 decoder layers; float32, the all_linear
adapter) through vista-run's VISTA pipeline, one optimizer step of each stage at per-device batch 1 (2 for
Stage 1's pairs), with gradient checkpointing off and on. Each stage's measured peak (the resident set's
high-water mark from the stage's start, train_summary.json's "memory") against models/memory.py's estimate
for exactly that configuration.

Each stage trains in a vista-run process of its own (the earlier stages reused from the artifact store), so its
process holds nothing of another stage's; a killed run reuses the stages it finished.
Both with glibc's malloc as it comes and with its mmap threshold fixed at 128 KiB (MALLOC_MMAP_THRESHOLD_), which
returns freed blocks to the system: the difference is memory the allocator keeps, not tensors the estimate misses.
Usage: MUJOCO_GL=egl python benchmarks/openvla_7b_width.py [--settings off on] [--allocators glibc mmap>128K]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from common import OUT, bench_store, machine, write_section

HERE = OUT / "openvla_7b_width"
BIN = Path(sys.executable).parent
STAGES = ("stage0", "stage1", "stage2")


ALLOCATORS = {  # glibc's malloc as it comes, and with its mmap threshold fixed (the environment, before the process starts)
    "glibc": {},
    "mmap>128K": {"MALLOC_MMAP_THRESHOLD_": "131072"},
}


def pipeline(store: Path, checkpointing: bool, allocator: str) -> Path:
    """The three stages, each trained in a vista-run of its own (the earlier ones reused from the artifact store),
    so that each stage's process starts with nothing of another stage's in memory."""
    job = HERE / f"checkpointing_{'on' if checkpointing else 'off'}_{allocator.replace('>', '_')}"
    for last in range(len(STAGES)):
        cmd = [
            str(BIN / "vista-run"),
            "profile=smoke",
            "experiment=vista",
            f"pipeline.stages=[{','.join(STAGES[: last + 1])}]",
            "model=openvla_7b_random",
            "model.text.num_layers=2",
            "model.dtype=float32",
            "model.image_size=224",
            f"model.gradient_checkpointing={str(checkpointing).lower()}",
            f"data.path={store}",
            "threads=2",
            "trainer.max_steps=1",
            *(f"{key}.max_steps=1" for key in STAGES),
            "stage0.batch_size=1",
            "stage1.batch_size=2",
            "stage2.batch_size=1",
            "data.val_batch_size=1",
            "trainer.limit_val_batches=1",
            "vc.enabled=false",
            "pipeline.evaluate=false",
            "logger=csv",
            "trainer.progress_bar=none",
            f"pipeline.artifacts={job / 'artifacts'}",
            f"tracks.path={HERE / 'tracks'}",
            "tracks.segment_length=8",
            "tracks.segment_stride=4",
            f"hydra.run.dir={job / 'job'}",
        ]
        start = time.perf_counter()
        subprocess.run(cmd, check=True, env={**os.environ, **ALLOCATORS[allocator]})
        print(
            f"checkpointing {'on' if checkpointing else 'off'}, {allocator}, {STAGES[last]}: {time.perf_counter() - start:.0f} s",
            flush=True,
        )
    return job


def stage_summaries(job: Path) -> dict[str, dict]:
    stages = json.loads((job / "job" / "pipeline.json").read_text())["stages"]
    out = {}
    for key, stage in zip(STAGES, stages, strict=True):
        out[key] = json.loads((Path(stage["artifact"]) / "train_summary.json").read_text())
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--settings", nargs="+", default=["off", "on"], choices=["off", "on"])
    parser.add_argument("--allocators", nargs="+", default=list(ALLOCATORS), choices=list(ALLOCATORS))
    args = parser.parse_args()
    store = bench_store(n_episodes=4, image_size=224)
    rows = []
    for setting, allocator in [(s, a) for a in args.allocators for s in args.settings]:
        job = pipeline(store, setting == "on", allocator)
        for key, summary in stage_summaries(job).items():
            memory, batch = summary["memory"], summary["batch"]
            estimate, measured = memory["estimate_gib"], memory["measured"]
            training = measured["fit_peak_gib"] - measured["start_gib"]
            rows.append(
                f"| {key} ({summary['stage']}) | {setting} | {allocator} | {batch['per_device']} | {estimate['parameters']:.2f} | "
                f"{estimate['adapter'] + estimate['gradients'] + estimate['optimizer']:.2f} | {estimate['activations']:.2f} | "
                f"{estimate['total']:.2f} | {training:.2f} | {estimate['total'] / training:.2f} | "
                f"{measured['setup_peak_gib'] - measured['start_gib']:.2f} | {summary['train_seconds']:.0f} |"
            )
    write_section(
        "openvla_7b_width",
        "\n".join(
            [
                "## OpenVLA-7B's width trained on the CPU (`MUJOCO_GL=egl python benchmarks/openvla_7b_width.py`)\n",
                f"{machine()}; `model=openvla_7b_random model.text.num_layers=2` (full towers and projector, Llama-2 7B's "
                "width, embeddings and LM head, 2 decoder layers), float32, LoRA all_linear, one optimizer step per stage "
                "through vista-run. Measured (train_summary.json): the resident set's peak during training (fit) over its "
                "value at the stage's start, and the same for building the model before it (setup); estimated: "
                "models/memory.py for the same configuration, which counts live tensors. malloc: glibc as it comes keeps "
                "freed intermediates of the forward resident (its mmap threshold grows with each large free); with "
                "`MALLOC_MMAP_THRESHOLD_=131072` in the environment, large blocks go back to the system when freed. GiB.\n",
                "| stage | gradient checkpointing | malloc | per-device batch | weights | adapter + grads + Adam | activations | "
                "estimate | measured (fit) | estimate / measured | setup peak | stage seconds |",
                "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
                *rows,
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
