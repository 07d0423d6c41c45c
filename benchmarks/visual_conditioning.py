"""Visual conditioning cost per frame: one teacher-forced pass per image (clean, noised) over the sampled
prefix, against the naive per-position recomputation (two full passes for each of the M positions).
Both include sampling the prefix from the clean-image policy with the KV cache. Then a policy query of an
evaluation that records VC, for a batch of `--frames` observations: the chunks and the VC decoded apart
(act, then visual_conditioning sampling its own prefixes) against together (act_and_measure: one decoding
loop for the greedy chunks, the sampled prefixes and their noised-image twins, with no teacher-forced pass).
Usage: python benchmarks/visual_conditioning.py [--frames 8] [--size 128]
"""

from __future__ import annotations

import argparse
import time

import torch
from common import best_of, machine, tiny_stage0, write_section


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=8)
    p.add_argument("--size", type=int, default=128)
    args = p.parse_args()
    from vista_exp.models.visual_conditioning import (
        diffusion_noise,
        sample_prefix,
        visual_conditioning,
        visual_conditioning_stepwise,
    )
    from vista_exp.stages.visual_conditioning import fixed_frames

    cfg, vla, dm = tiny_stage0(args.size)
    vla.eval()
    frames = fixed_frames(dm.train_set, args.frames)
    one = {k: v[:1] for k, v in frames.items()}
    visual_conditioning(vla, one, torch.Generator().manual_seed(0))  # warm-up

    def per_frame(fn) -> float:
        start = time.perf_counter()
        for i in range(args.frames):
            fn({k: v[i : i + 1] for k, v in frames.items()}, torch.Generator().manual_seed(i))
        return (time.perf_counter() - start) / args.frames

    def naive(batch, gen):
        tokens = sample_prefix(vla, batch, gen, greedy=False)
        return visual_conditioning_stepwise(vla, batch, tokens, diffusion_noise(batch["pixel_values"], generator=gen))

    ours = per_frame(lambda b, g: visual_conditioning(vla, b, g))
    base = per_frame(naive)
    start = time.perf_counter()
    visual_conditioning(vla, frames, torch.Generator().manual_seed(0))
    batched = (time.perf_counter() - start) / args.frames
    images = [dm.store.frame(e % len(dm.store), 0) for e in range(args.frames)]
    tasks = [dm.store.attrs(e % len(dm.store))["language"] for e in range(args.frames)]
    rows = list(range(args.frames))

    def gens():
        return [torch.Generator().manual_seed(i) for i in rows]

    def apart():
        vla.act(images, tasks)
        visual_conditioning(vla, vla.prompt_batch(images, tasks), gens())

    def together():
        vla.act_and_measure(images, tasks, rows, gens())

    t_act = best_of(lambda: vla.act(images, tasks))
    t_apart, t_together = best_of(apart), best_of(together)
    m = vla.n_action_tokens
    md = [
        f"## Visual conditioning per frame (`python benchmarks/visual_conditioning.py --size {args.size}`)",
        "",
        f"Tiny Llava at {args.size} px, M = {m} action tokens, full-vocabulary KL; {args.frames} frames; {machine()}.",
        "",
        "| method | s/frame | speed-up over naive |",
        "|---|---:|---:|",
        f"| naive: 2 passes per position ({2 * m} passes) | {base:.3f} | 1.0x |",
        f"| ours: one batched teacher-forced pass (clean + noised), one frame at a time | {ours:.3f} | {base / ours:.1f}x |",
        f"| the same, {args.frames} frames batched | {batched:.3f} | {base / batched:.1f}x |",
        "",
        f"Goal: at least 10x. {'Met' if base / ours >= 10 else 'NOT met'} one frame at a time. Both include sampling "
        f"the {m}-token prefix from the clean image with the KV cache, which bounds the speed-up.",
        "",
        f"A policy query of an evaluation with VC recorded, {args.frames} observations in one batch (best of 3):",
        "",
        "| query | s | VC's added cost over the chunks alone |",
        "|---|---:|---:|",
        f"| chunks alone (act) | {t_act:.3f} | - |",
        f"| chunks, then VC with its own prefix decoding | {t_apart:.3f} | {t_apart / t_act - 1:+.0%} |",
        f"| chunks and VC in one decoding loop, clean and noised twins, no teacher-forced pass (act_and_measure) | "
        f"{t_together:.3f} | {t_together / t_act - 1:+.0%} |",
        "",
        f"Measuring in the chunks' loop: {t_apart / t_together:.2f}x faster per VC-recording query.",
    ]
    write_section("visual_conditioning", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
