"""Decoding speed: the compiled one-token step on a cache sized once (models/decoding.py, `eval.compile`)
against the reference loop (transformers' language model called once per token with its DynamicCache), per
action chunk of M = 56 greedy tokens, prefill included, at batch 1 and batch 16. The variants, and the prefill
alone (the prompt and image pass every variant runs once per chunk), are timed in turn, round after round, in
one process. The table gives medians; the median of each round's speed-up (a round's variants run within
seconds of each other, so a machine's drift over minutes cancels); the time of each of the M - 1 one-token steps
after the prefill; the compilation time of each shape (the first call; inductor's caches on disk were emptied
first); and whether the tokens equal the reference's.

Usage: python benchmarks/decode_speed.py [--rounds 7] [--size 64]
"""

from __future__ import annotations

import argparse
import atexit
import copy
import os
import shutil
import statistics
import tempfile
import time

import torch
from common import machine, tiny_stage0, write_section


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--size", type=int, default=64)
    args = p.parse_args()
    cold = tempfile.mkdtemp(prefix="inductor-")  # a cold start, as on a new machine
    atexit.register(shutil.rmtree, cold, ignore_errors=True)
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = cold
    from vista_exp.data.samples import collate
    from vista_exp.stages.sft import prompt_part

    cfg, reference, dm = tiny_stage0(args.size)
    reference.eval()
    variants = {"reference loop (transformers, DynamicCache)": reference}
    for name, autotune in (("compiled step", False), ("compiled step, max-autotune", True)):
        vla = copy.deepcopy(reference)
        vla.compile_decoding(autotune=autotune)
        variants[name] = vla
    n = len(dm.train_set)
    rows = []
    for b in (1, 16):
        batch = prompt_part(
            collate([dm.train_set[(7 * k) % n] for k in range(b)], reference.tokenizer.pad_id), reference.n_action_tokens + 1
        )
        pick = lambda logits: reference.next_token(logits, None)  # noqa: E731
        first, tokens, times = {}, {}, {name: [] for name in variants}
        prefill = []
        with torch.no_grad():
            for name, vla in variants.items():
                start = time.perf_counter()
                tokens[name] = vla.decode(batch, pick)
                first[name] = time.perf_counter() - start
            for _ in range(args.rounds):
                for name, vla in variants.items():
                    start = time.perf_counter()
                    vla.decode(batch, pick)
                    times[name].append(time.perf_counter() - start)
                start = time.perf_counter()
                reference.prefill(batch)
                prefill.append(time.perf_counter() - start)
        reference_name = next(iter(variants))
        ref_tokens = tokens[reference_name]
        steps = reference.n_action_tokens - 1
        rows.append(f"| {b} | prefill alone (in every variant) | {1000 * statistics.median(prefill):.0f} | | | | |")
        for name in variants:
            ms = statistics.median(times[name])
            # each round's own ratio: a machine's speed can drift over minutes, alike for the variants of one round
            speedup = statistics.median(r / t for r, t in zip(times[reference_name], times[name]))
            per_step = statistics.median((t - p) / steps for t, p in zip(times[name], prefill))
            same = bool(torch.equal(tokens[name], ref_tokens))
            rows.append(f"| {b} | {name} | {1000 * ms:.0f} | {speedup:.2f}x | {1000 * per_step:.2f} | {first[name]:.1f} | {same} |")
    md = [
        f"## Decoding speed: the compiled step against the reference loop (`python benchmarks/decode_speed.py --size {args.size}`)",
        "",
        f"Tiny Llava at {args.size} px ({cfg.model.text.num_layers} Llama layers of width {cfg.model.text.hidden_size}), "
        f"{reference.n_action_tokens} greedy tokens per chunk, prefill included; medians of {args.rounds} rounds, the variants "
        f"alternating; {machine()}. Speed-up: the median over the rounds of the reference loop's time over the variant's "
        f"in the same round. Per step: the chunk's time after the prefill over its {reference.n_action_tokens - 1} one-token steps. "
        "First call: the compilation of that shape from cold caches.",
        "",
        "| batch | decoding | ms per chunk | speed-up | per step (ms) | first call (s) | same tokens |",
        "|---:|---|---:|---:|---:|---:|---|",
        *rows,
    ]
    write_section("decode_speed", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
