"""Decoding speed: the compiled prompt pass and one-token step on a cache sized once (models/decoding.py,
`eval.compile`) against the reference loop (transformers' Llava forward for the prompt, then its language model
called once per token with its DynamicCache), per action chunk of M = 56 greedy tokens, prefill included, at
batch 1 and batch 16. The variants, and each one's prefill alone (the prompt and image pass, once per chunk),
are timed in turn, round after round, in one process. The table gives medians; the median of each round's
speed-up (a round's variants run within seconds of each other, so a machine's drift over minutes cancels); the
time of each of the M - 1 one-token steps after the variant's own prefill; the compilation time of each shape
(the first call; inductor's caches on disk were emptied first); and whether the tokens equal the reference's.

A roofline row per batch bounds what any decoder of the same arithmetic can reach on this machine: the chunk's
matrix products (counted by torch's FlopCounterMode on the reference's own prefill and chunk) at the rate of a
float32 GEMM whose operands L3 holds (the faster of MKL's and oneDNN's: on AMD CPUs MKL takes an AVX2 path, at
under half of oneDNN's AVX-512 rate), and each step's reads (the language model's weights and the key/value
cache up to that step) at the read rate of a buffer of their size, whichever takes longer, with nothing else
costing time.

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
from common import best_of, machine, param_bytes, tiny_stage0, write_section
from torch.utils.flop_counter import FlopCounterMode

GEMM_SIDE = 1024  # three 4 MB operands, which L3 holds: the rate is the arithmetic's, not the memory's


def gemm_rate(n: int = GEMM_SIDE) -> float:
    """FLOP/s of an n x n x n float32 product at torch's thread count, the faster of MKL's (torch.matmul) and
    oneDNN's on a prepacked weight (the linear layers of the compiled code, which freezing prepacks): the
    machine's arithmetic peak. On AMD CPUs MKL takes an AVX2 path, at under half of oneDNN's AVX-512 rate."""
    a, w = torch.randn(n, n), torch.randn(n, n)
    best = best_of(lambda: a @ w, 5)
    if torch.backends.mkldnn.is_available():
        packed = torch.ops.mkldnn._reorder_linear_weight(w, n)
        best = min(best, best_of(lambda: torch.ops.mkldnn._linear_pointwise(a, packed, None, "none", [], ""), 5))
    return 2 * n**3 / best


def read_rate(n_bytes: int) -> float:
    """Bytes/s of a sum over a float32 buffer of n_bytes: reading data of that size where it lives (L3 for a few MB)."""
    x = torch.randn(max(n_bytes // 4, 1))
    return x.numel() * 4 / best_of(x.sum, 20)


def chunk_work(vla, batch, pick, steps: int) -> tuple[float, float, list[int]]:
    """What a chunk must compute and read: (the prefill's FLOPs, each one-token step's FLOPs, each step's bytes
    read: the language model's weights and the key/value cache of the prompt and the tokens so far), the FLOPs
    those of the reference's own matrix products (FlopCounterMode)."""
    with FlopCounterMode(display=False) as counted:
        cache, _, _ = vla.prefill(batch)
    prefill_flops = counted.get_total_flops()
    with FlopCounterMode(display=False) as counted:
        vla.decode(batch, pick)
    step_flops = (counted.get_total_flops() - prefill_flops) / steps
    weights = param_bytes(vla.llava.model.language_model, vla.llava.lm_head)
    keys = cache.layers[0].keys  # [B, H_kv, L, hd]
    per_slot = 2 * len(cache.layers) * keys[:, :, 0].numel() * keys.element_size()  # keys and values, all layers
    return prefill_flops, step_flops, [weights + per_slot * (keys.shape[2] + t) for t in range(1, steps + 1)]


def roofline(work: tuple[float, float, list[int]], peak: float, rate: float) -> float:
    """The least time of a chunk's work (chunk_work) at `peak` FLOP/s and `rate` bytes/s read: the prefill's
    products, then per step the longer of its products and its reads."""
    prefill_flops, step_flops, reads = work
    return prefill_flops / peak + sum(max(step_flops / peak, r / rate) for r in reads)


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
    for name, autotune in (("compiled decoding", False), ("compiled decoding, max-autotune step", True)):
        vla = copy.deepcopy(reference)
        vla.compile_decoding(autotune=autotune)
        variants[name] = vla
    n = len(dm.train_set)
    steps = reference.n_action_tokens - 1  # one-token steps after the prefill
    rows, peaks = [], []
    for b in (1, 16):
        batch = prompt_part(
            collate([dm.train_set[(7 * k) % n] for k in range(b)], reference.tokenizer.pad_id), reference.n_action_tokens + 1
        )
        pick = lambda logits: reference.next_token(logits, None)  # noqa: E731
        first, tokens, times = {}, {}, {name: [] for name in variants}
        prefill = {name: [] for name in variants}  # each variant's own prompt and image pass
        floors, round_peaks = [], []
        with torch.no_grad():
            work = chunk_work(reference, batch, pick, steps)
            for name, vla in variants.items():
                start = time.perf_counter()
                tokens[name] = vla.decode(batch, pick)
                first[name] = time.perf_counter() - start
            for _ in range(args.rounds):
                for name, vla in variants.items():
                    start = time.perf_counter()
                    vla.decode(batch, pick)
                    times[name].append(time.perf_counter() - start)
                for name, vla in variants.items():
                    start = time.perf_counter()
                    vla.prompt_pass(batch)
                    prefill[name].append(time.perf_counter() - start)
                # the machine's rates in the same round, so that its drift over minutes cancels in the bound too
                round_peaks.append(gemm_rate())
                floors.append(roofline(work, round_peaks[-1], read_rate(sum(work[2]) // len(work[2]))))
        reference_name = next(iter(variants))
        ref_tokens = tokens[reference_name]
        for name in variants:
            rows.append(f"| {b} | {name}: its prefill alone | {1000 * statistics.median(prefill[name]):.0f} | | | | |")
        for name in variants:
            ms = statistics.median(times[name])
            # each round's own ratio: a machine's speed can drift over minutes, alike for the variants of one round
            speedup = statistics.median(r / t for r, t in zip(times[reference_name], times[name]))
            per_step = statistics.median((t - p) / steps for t, p in zip(times[name], prefill[name]))
            same = bool(torch.equal(tokens[name], ref_tokens))
            rows.append(f"| {b} | {name} | {1000 * ms:.0f} | {speedup:.2f}x | {1000 * per_step:.2f} | {first[name]:.1f} | {same} |")
        bound = statistics.median(r / f for r, f in zip(times[reference_name], floors))
        floor_step = statistics.median((f - work[0] / g) / steps for f, g in zip(floors, round_peaks))
        peaks += round_peaks
        rows.append(
            f"| {b} | roofline: its arithmetic and reads at this machine's rates | {1000 * statistics.median(floors):.0f} | {bound:.2f}x | {1000 * floor_step:.2f} | | |"
        )
    md = [
        f"## Decoding speed: the compiled step against the reference loop (`python benchmarks/decode_speed.py --size {args.size}`)",
        "",
        f"Tiny Llava at {args.size} px ({cfg.model.text.num_layers} Llama layers of width {cfg.model.text.hidden_size}), "
        f"{reference.n_action_tokens} greedy tokens per chunk, prefill included; medians of {args.rounds} rounds, the variants "
        f"alternating; {machine()}. Speed-up: the median over the rounds of the reference loop's time over the variant's "
        f"in the same round. Per step: the chunk's time after the variant's own prefill over its {steps} one-token steps. "
        "First call: the compilation of that shape (prompt pass and step) from cold caches. Roofline: the chunk's products "
        f"at a {GEMM_SIDE}^3 float32 GEMM's rate (the faster of MKL's and oneDNN's; median {statistics.median(peaks) / 1e9:.0f} GFLOP/s), each step's reads (weights, key/value cache) at the read rate of a "
        "buffer of their size, whichever is longer, the rates measured in each round; its speed-up, the median of each round's "
        "reference time over it, is the most any decoder of the same arithmetic can reach on this machine.",
        "",
        "| batch | decoding | ms per chunk | speed-up | per step (ms) | first call (s) | same tokens |",
        "|---:|---|---:|---:|---:|---:|---|",
        *rows,
    ]
    write_section("decode_speed", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
