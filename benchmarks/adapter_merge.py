"""Evaluation-time cost of a LoRA stage's adapter: a Stage 2-like policy (the cpu profile's tiny Stage 0 with a
trained-looking all-linear r = 32 adapter on top) decoding action chunks with the peft adapter active, against
the same policy with the adapter folded into its weights (what `load_policy` does for evaluation).
Batch 8 is the vectorised runner's width on Meta-World; batch 1 one simulator's (eval.num_envs=1).
Usage: python benchmarks/adapter_merge.py [--size 64] [--calls 5]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from common import ROOT, machine, rate, tiny_stage0, write_section
from omegaconf import OmegaConf


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--size", type=int, default=64)
    p.add_argument("--calls", type=int, default=5)
    args = p.parse_args()
    from vista_exp.models.lora import merge_adapter

    cfg, vla, _ = tiny_stage0(args.size)
    vla.eval()
    lora = OmegaConf.load(str(ROOT / "conf" / "model" / "lora" / "all_linear.yaml"))
    vla.new_adapter(lora)
    g = torch.Generator().manual_seed(0)
    for name, param in vla.named_parameters():
        if "lora_B" in name:  # a fresh adapter's B is zero; a trained one is not (and then costs the same)
            param.data.normal_(0, 0.02, generator=g)
    rng = np.random.default_rng(0)
    batches = {
        b: vla.prompt_batch(
            [rng.integers(0, 256, (args.size, args.size, 3), dtype=np.uint8) for _ in range(b)], ["press the button from the top"] * b
        )
        for b in (1, 8)
    }

    def decode(b: int):
        with torch.no_grad():
            return vla.predict_tokens(batches[b])

    active = {b: rate(lambda b=b: decode(b), args.calls, warmup=1) for b in batches}
    tokens = {b: decode(b) for b in batches}
    vla.backbone = merge_adapter(vla.backbone)
    merged = {b: rate(lambda b=b: decode(b), args.calls, warmup=1) for b in batches}
    same = all(torch.equal(tokens[b], decode(b)) for b in batches)
    md = [
        f"## A LoRA stage's policy at evaluation, adapter active against merged (`python benchmarks/adapter_merge.py "
        f"--size {args.size} --calls {args.calls}`)",
        "",
        f"Tiny Llava at {args.size} px with an all-linear r = {lora.r} adapter, {vla.n_action_tokens} action tokens decoded "
        f"greedily with the KV cache; {machine()}. Same tokens merged and unmerged: {same}.",
        "",
        "| batch | adapter active, ms per chunk | merged, ms per chunk | speed-up |",
        "|---:|---:|---:|---:|",
    ]
    md += [f"| {b} | {1000 / active[b]:.0f} | {1000 / merged[b]:.0f} | {merged[b] / active[b]:.2f}x |" for b in batches]
    write_section("adapter_merge", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
