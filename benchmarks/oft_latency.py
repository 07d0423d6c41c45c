"""Action-chunk latency: the OFT head's single parallel pass against the discrete head decoding the H*D
tokens autoregressively with the KV cache, on the same backbone and prompt (batch 1, as in a rollout).
Usage: python benchmarks/oft_latency.py [--size 128] [--calls 20]
"""

from __future__ import annotations

import argparse

from common import ROOT, machine, rate, tiny_stage0, write_section
from omegaconf import OmegaConf


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--calls", type=int, default=20)
    args = p.parse_args()
    from vista_exp.data.samples import collate
    from vista_exp.stages.sft import prompt_part

    cfg, vla, dm = tiny_stage0(args.size)
    vla.eval()
    batch = prompt_part(collate([dm.train_set[0]], vla.tokenizer.pad_id), vla.n_action_tokens + 1)
    discrete = rate(lambda: vla.predict(batch), args.calls)
    vla.set_head(OmegaConf.load(str(ROOT / "conf" / "head" / "oft.yaml")))
    vla.eval()
    oft = rate(lambda: vla.predict(batch), args.calls)
    m = vla.n_action_tokens
    md = [
        f"## Action-chunk latency, OFT against discrete (`python benchmarks/oft_latency.py --size {args.size}`)",
        "",
        f"Tiny Llava at {args.size} px, one observation, H = {vla.horizon}, D = {vla.action_dim} ({m} action positions); {machine()}.",
        "",
        "| head | ms per chunk | speed-up |",
        "|---|---:|---:|",
        f"| discrete: {m} autoregressive steps with the KV cache | {1000 / discrete:.1f} | 1.0x |",
        f"| OFT: one forward pass over [prompt, {m} placeholders] + MLP | {1000 / oft:.1f} | {oft / discrete:.1f}x |",
    ]
    write_section("oft_latency", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
