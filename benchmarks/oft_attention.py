"""OFT attention layouts on the same data, steps and seeds: OpenVLA-OFT's (all positions bidirectional, latents
at the position before each placeholder) against the causal prefix with a bidirectional action block.
Reports validation L1 of the one-pass prediction (normalized actions) and training time per step.
Each finished run is kept in benchmarks/out/oft_attention/<layout>_<seed>_<steps>.json, so a killed
benchmark resumes where it stopped.
Usage: python benchmarks/oft_attention.py [--steps 300] [--seeds 0 1] [--size 64]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import lightning as L
import torch
from common import OUT, ROOT, machine, tiny_stage0, write_section
from omegaconf import OmegaConf

LAYOUTS = ("openvla_oft", "causal_prefix")


def train_one(attention: str, seed: int, steps: int, size: int) -> tuple[float, float]:
    """(validation action L1, seconds per training step) of an OFT policy trained from a seeded tiny model."""
    done = OUT / "oft_attention" / f"{attention}_{seed}_{steps}_{size}.json"
    if done.exists():
        return tuple(json.loads(done.read_text()))  # type: ignore[return-value]
    result = run_one(attention, seed, steps, size)
    done.parent.mkdir(parents=True, exist_ok=True)
    tmp = done.with_suffix(".tmp")
    tmp.write_text(json.dumps(result))
    tmp.replace(done)
    return result


def run_one(attention: str, seed: int, steps: int, size: int) -> tuple[float, float]:
    from vista_exp.stages import SFTModule
    from vista_exp.train import build_trainer

    L.seed_everything(seed, workers=True, verbose=False)
    cfg, vla, dm = tiny_stage0(
        size,
        "head=oft",
        f"head.attention={attention}",
        f"seed={seed}",
        f"trainer.max_steps={steps}",
        f"trainer.val_check_interval={steps}",
        "trainer.progress_bar=none",
        "vc.enabled=false",
        "logger.csv.enabled=false",
        "logger.wandb.enabled=false",
    )
    module = SFTModule(
        vla,
        cfg.stage.lr,
        cfg.stage.weight_decay,
        True,
        schedule=cfg.stage.schedule,
        warmup_steps=cfg.stage.warmup_steps,
        min_lr_ratio=cfg.stage.min_lr_ratio,
    )
    trainer = build_trainer(cfg, OUT / "oft_attention" / f"{attention}_{seed}", steps)
    start = time.perf_counter()
    trainer.fit(module, dm)
    seconds = time.perf_counter() - start
    return float(trainer.callback_metrics["val/action_l1"]), seconds / steps


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--size", type=int, default=64)
    args = p.parse_args()
    torch.set_num_threads(2)
    rows = {a: [train_one(a, s, args.steps, args.size) for s in args.seeds] for a in LAYOUTS}
    base = statistics.mean(r[1] for r in rows["causal_prefix"])
    md = [
        f"## OFT attention layouts (`python benchmarks/oft_attention.py --steps {args.steps} --size {args.size} "
        f"--seeds {' '.join(map(str, args.seeds))}`)",
        "",
        f"The cpu profile's tiny model trained from scratch with `head=oft` for {args.steps} steps on 16 generated "
        f"episodes at {args.size} px (batch {OmegaConf.load(ROOT / 'conf/profile/cpu.yaml').data.batch_size}), one run "
        f"per seed; validation L1 of the one-pass prediction on normalized actions (lower is better); {machine()}.",
        "",
        "| layout | val L1 per seed | mean | s per step | time vs causal_prefix |",
        "|---|---|---:|---:|---:|",
    ]
    for a in LAYOUTS:
        l1 = [r[0] for r in rows[a]]
        sec = statistics.mean(r[1] for r in rows[a])
        md.append(f"| {a} | {', '.join(f'{x:.4f}' for x in l1)} | {statistics.mean(l1):.4f} | {sec:.3f} | {sec / base:.2f}x |")
    write_section("oft_attention", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
