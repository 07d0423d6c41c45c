"""The one script to run when a GPU is lent: each stage's step time, tokens/s, peak memory and MFU.

OpenVLA-7B's exact shapes with random weights in bf16 (model=openvla_7b_random: no checkpoint needed) and
then prismatic_tiny, each with LoRA on every linear layer (the paper's setting): 20 optimizer steps of
Stage 0 (SFT), Stage 1 (track DPO, the Stage 0 model as reference) and Stage 2 (distillation from the
Stage 1 teacher), each at the largest per-device batch that fits (tried from --max-batch down, halving on
out-of-memory). Through the project's own setup_stage/build_datamodule/build_module and a Lightning Trainer
(bf16-mixed), on a generated 224-px store with LK tracks.

MFU counts the model FLOPs a step needs, over the GPU's dense bf16 peak: 2 x parameters x tokens for each
forward, and the same again for each backward (the input gradients; weight gradients are the adapter's
alone and are not counted), over every token each tower and the LM see. Stage 1 adds the reference's
forward, Stage 2 the teacher's.

Usage: python benchmarks/gpu_check.py [--models openvla_7b_random prismatic_tiny] [--steps 20] [--max-batch 32]
Without CUDA it prints that and exits 0 (`make bench` keeps the last figures); --cpu runs it on the CPU at toy
size to check the script itself.
"""

from __future__ import annotations

import argparse
import json
import time

import lightning as L
import torch
from common import OUT, compose, write_section

# dense bf16 tensor-core peaks, FLOP/s, by device-name fragment (vendor data sheets, SXM parts)
PEAK_BF16 = {"H200": 989e12, "H100 PCIe": 756e12, "H100": 989e12, "A100": 312e12, "L40S": 362e12, "A10G": 70e12}
WARMUP = 5  # steps not timed (kernel selection, allocator growth)


def peak_flops(name: str) -> float | None:
    return next((v for k, v in PEAK_BF16.items() if k in name), None)


class StepTimer(L.Callback):
    """Wall time of every optimizer step (CUDA synchronised) and the tokens each step's batch holds."""

    def __init__(self):
        self.times, self.tokens, self.images, self._start = [], [], [], 0.0

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        self._start = time.perf_counter()

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        self.times.append(time.perf_counter() - self._start)
        parts = [batch[k] for k in ("plain", "track")] if "plain" in batch else [batch]
        self.tokens.append(sum(int(p["input_ids"].numel()) for p in parts))
        self.images.append(sum(int(p["input_ids"].shape[0]) for p in parts))

    def step_seconds(self) -> float:
        timed = self.times[WARMUP:] or self.times
        return sum(timed) / len(timed)


def parameter_counts(vla) -> tuple[int, int]:
    """(LM parameters that run, vision-tower + projector parameters that run), excluding never-run parts."""
    from vista_exp.models.lora import never_run

    base = vla.llava
    skip = never_run(base)
    lm = vision = 0
    for name, p in base.named_parameters():
        if any(name.startswith(s) for s in skip) or "lora_" in name:
            continue
        if "language_model" in name or name.startswith("lm_head"):
            lm += p.numel()
        else:
            vision += p.numel()
    return lm, vision


# forward-equivalent passes per stage: (policy forward + backward) = 2, plus 1 per frozen model's forward
PASSES = {"sft": 2, "track_dpo": 3, "distill": 3}


def step_flops(stage: str, vla, tokens: int, images: int) -> float:
    lm, vision = parameter_counts(vla)
    patches = vla.spec.n_image_tokens
    forward = 2 * lm * tokens + 2 * vision * patches * images
    if stage == "distill":  # student on the plain half, teacher on the track half: one pass each on half the batch
        return forward * 1.5
    return forward * PASSES[stage]


def run_stage(cfg, key: str, vla, store, batch: int, steps: int) -> dict:
    """One stage at a per-device batch: step time, tokens/s, peak memory (raises torch.OutOfMemoryError)."""
    from omegaconf import OmegaConf

    from vista_exp.train import build_datamodule, build_module, build_trainer

    cfg = OmegaConf.merge(cfg, {key: {"batch_size": batch, "max_steps": steps}})  # the stage stays in its config (its interpolations)
    stage = cfg[key]
    dm = build_datamodule(cfg, stage, vla, store)
    module = build_module(stage, vla)
    timer = StepTimer()
    trainer = build_trainer(cfg, OUT / "gpu_check_run", steps, [timer])
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    trainer.fit(module, dm)
    seconds = timer.step_seconds()
    tokens = sum(timer.tokens) / len(timer.tokens)
    images = sum(timer.images) / len(timer.images)
    flops = step_flops(stage.name, vla, tokens, images)
    return {
        "stage": stage.name,
        "batch": batch,
        "step_s": seconds,
        "tokens_per_s": tokens / seconds,
        "samples_per_s": batch / seconds,
        "flops_per_step": flops,
        "peak_gib": torch.cuda.max_memory_allocated() / 2**30 if torch.cuda.is_available() else None,
    }


def largest_batch(cfg, key, vla, store, steps: int, start: int) -> dict:
    batch = start
    while batch >= (2 if key == "stage1" else 1):
        try:
            return run_stage(cfg, key, vla, store, batch, steps)
        except torch.OutOfMemoryError:
            torch.cuda.empty_cache()
            print(f"{key}: batch {batch} does not fit; trying {batch // 2}", flush=True)
            batch //= 2
    raise RuntimeError(f"{key} does not fit at the smallest batch")


def check_model(name: str, steps: int, max_batch: int, device: str) -> list[dict]:
    from vista_exp.data.synthetic import write_synthetic_store
    from vista_exp.pipeline import ensure_tracks
    from vista_exp.train import setup_stage

    size = 224
    store = OUT / f"store_12x{size}"
    if not (store / "stats.json").exists():
        write_synthetic_store(store, n_episodes=12, image_size=size, seed=0)
    trainer = ["trainer=gpu", "trainer.precision=bf16-mixed"] if device == "cuda" else ["trainer=cpu"]
    overrides = [
        "profile=gpu",
        *trainer,
        f"model={name}",
        f"data.path={store}",
        "logger=csv",
        "vc.enabled=false",
        "trainer.progress_bar=none",
        "trainer.limit_val_batches=0",
        "trainer.enable_checkpointing=false",
        "data.val_fraction=0",
        "data.num_workers=4",
        f"tracks.path={OUT}/tracks_12x{size}",
        "tracks.segment_length=null",
        f"trainer.max_steps={steps}",
    ]
    if name == "prismatic_tiny":
        overrides += [
            "model/lora=all_linear",
            f"model.image_size={size}",
            "model.vision.featurizer.patch=14",
            "model.vision.fused_featurizer.patch=14",
        ]
    if device == "cpu":
        overrides += ["model.dtype=float32"]
    cfg = compose(*overrides, command="run")
    ensure_tracks(cfg)
    torch.manual_seed(0)
    start = time.perf_counter()
    vla, dm, _ = setup_stage(cfg, cfg.stage0)  # on the CPU, in bf16 with CUDA (model.dtype=auto); fit moves it
    built = time.perf_counter() - start
    rows = []
    for key in ("stage0", "stage1", "stage2"):
        if key != "stage0":
            vla.new_adapter(cfg[key].lora)
            vla.train()
        first = rows[0]["batch"] if rows else max_batch
        row = largest_batch(cfg, key, vla, dm.store, steps, first)
        row.update({"model": name, "key": key, "build_s": built})
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def table(rows: list[dict], device_name: str, peak: float | None) -> str:
    lines = [
        "## GPU check (`benchmarks/gpu_check.py`)\n",
        f"{device_name}; LoRA r=32 on every linear layer, bf16-mixed, "
        f"{WARMUP} warm-up steps untimed; MFU against {peak / 1e12:.0f} TFLOP/s dense bf16.\n"
        if peak
        else f"{device_name}; no bf16 peak known for it, so no MFU.\n",
        "| model | stage | per-device batch | step (s) | tokens/s | samples/s | peak memory (GiB) | MFU |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        mfu = f"{100 * r['flops_per_step'] / r['step_s'] / peak:.1f}%" if peak else "-"
        mem = f"{r['peak_gib']:.1f}" if r["peak_gib"] is not None else "-"
        lines.append(
            f"| {r['model']} | {r['key']} ({r['stage']}) | {r['batch']} | {r['step_s']:.3f} | {r['tokens_per_s']:.0f} | "
            f"{r['samples_per_s']:.1f} | {mem} | {mfu} |"
        )
    by_model = {}
    for r in rows:
        by_model.setdefault(r["model"], {})[r["key"]] = r
    for model, stages in by_model.items():
        if "stage0" in stages and "stage1" in stages:
            s0, s1 = stages["stage0"], stages["stage1"]
            lines.append(
                f"\n{model}: Stage 1 step / Stage 0 step = {s1['step_s'] / s0['step_s']:.2f} "
                f"(at per-device batches {s1['batch']} and {s0['batch']})."
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["openvla_7b_random", "prismatic_tiny"])
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--max-batch", type=int, default=32)
    parser.add_argument("--cpu", action="store_true", help="run on the CPU (checks the script, not a GPU)")
    args = parser.parse_args()
    if not torch.cuda.is_available() and not args.cpu:
        print("gpu_check: no CUDA device here; nothing measured (results.md keeps the last GPU figures)")
        return
    device = "cpu" if args.cpu else "cuda"
    name = torch.cuda.get_device_name(0) if device == "cuda" else "CPU (script check only)"
    start = time.perf_counter()
    rows = []
    for model in args.models:
        rows += check_model(model, args.steps, args.max_batch, device)
    OUT.mkdir(parents=True, exist_ok=True)
    result = {"device": name, "rows": rows, "seconds": time.perf_counter() - start}
    (OUT / "gpu_check.json").write_text(json.dumps(result, indent=2) + "\n")
    markdown = table(rows, name, peak_flops(name) if device == "cuda" else None)
    if device == "cuda":
        write_section("gpu_check", markdown)
    else:
        print(markdown)
    print(f"gpu_check: {result['seconds']:.0f} s in all; {OUT / 'gpu_check.json'}")


if __name__ == "__main__":
    main()
