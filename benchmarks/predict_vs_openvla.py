"""Batch-1 action prediction against OpenVLA's own, side by side on one tiny snapshot in the released layout:
OpenVLA's predict_action (its HF classes in its pinned stack, benchmarks/openvla_reference_predict.py, in a
process of its own) and our policy (load_policy of the same folder) with the reference decoding loop and with
the compiled decode step. The three are called in turn, one action each per round, on the same frames; the
table gives each one's median seconds per action and whether its actions equal OpenVLA's.

The snapshot: OpenVLA-7B's config and layout with toy sizes (the towers of tests/test_prismatic.py, a 2-layer
Llama of width 64) and a Llama-sized tokenizer (32,000 pieces and <PAD>, so OpenVLA's appended id 29871 and the
action bins 31744..31999 exist), float32, seeded random weights.

Usage: python benchmarks/predict_vs_openvla.py --reference-python /tmp/refenv/bin/python --openvla-src DIR [--rounds 15]
(DIR: a checkout of github.com/openvla/openvla; the reference venv as benchmarks/reference/openvla_predict.py
says; VISTA_OPENVLA_PYTHON and VISTA_OPENVLA_SRC set the two defaults. `make bench` skips it without them.)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
from common import OUT, machine, write_section
from openvla_7b_cpu import llama_sized_tokenizer
from test_prismatic import FEATURIZER, FUSED, OPENVLA_7B, STATS

HERE = OUT / "predict_vs_openvla"
INSTRUCTION = "pick up the black bowl between the plate and the ramekin and place it on the plate"
TEXT = {
    "vocab_size": 32064,
    "hidden_size": 64,
    "intermediate_size": 172,
    "num_hidden_layers": 2,
    "num_attention_heads": 2,
    "num_key_value_heads": 2,
    "pad_token_id": 32000,
    "rms_norm_eps": 1e-6,
}


def write_snapshot(folder: Path) -> Path:
    import torch
    from transformers import LlamaConfig

    from vista_exp.models.checkpoint import save_released
    from vista_exp.models.hf_tokenizer import HFTokenizer
    from vista_exp.models.prismatic import build_llava

    if (folder / "config.json").exists():
        return folder
    tok = llama_sized_tokenizer()
    probe = HERE / "tokenizer_probe"
    tok.save_pretrained(str(probe))
    image_id = HFTokenizer.from_folder(probe).image_id
    torch.manual_seed(0)
    model = build_llava(FEATURIZER, FUSED, LlamaConfig(**TEXT, tie_word_embeddings=False), image_id)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.02)
    towers = [{k: v for k, v in asdict(s).items() if k != "image_size"} for s in (FEATURIZER, FUSED)]
    config = {
        **OPENVLA_7B,
        "image_sizes": [32, 32],
        "timm_model_ids": ["tiny_dinov2", "tiny_siglip"],
        "vista_towers": towers,
        "text_config": {"model_type": "llama", **TEXT},
        "pad_token_id": 32000,
        "pad_to_multiple_of": 64,
        "n_action_bins": 256,
        "norm_stats": STATS,
        "torch_dtype": "float32",
    }
    return save_released(model, folder, config, tok, STATS)


class Reference:
    """OpenVLA's predict_action in its own process, one action per request."""

    def __init__(self, python: str, snapshot: Path, src: Path):
        script = Path(__file__).parent / "reference" / "openvla_predict.py"
        self.proc = subprocess.Popen(
            [python, str(script), str(snapshot), str(src)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        ready = self.proc.stdout.readline()
        if json.loads(ready or "null") != "ready":
            raise RuntimeError(f"OpenVLA's reference did not start (it printed {ready!r})")

    def __call__(self, seed: int) -> tuple[float, np.ndarray]:
        self.proc.stdin.write(json.dumps({"instruction": INSTRUCTION, "seed": seed}) + "\n")
        self.proc.stdin.flush()
        answer = json.loads(self.proc.stdout.readline())
        return answer["seconds"], np.array(answer["action"])

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def ours(policy):
    def call(seed: int) -> tuple[float, np.ndarray]:
        frame = np.random.default_rng(seed).integers(0, 255, (32, 32, 3), dtype=np.uint8)
        start = time.perf_counter()
        action = policy.act([frame], [INSTRUCTION])
        return time.perf_counter() - start, action.reshape(-1)

    return call


def main() -> None:
    import torch

    from vista_exp.models.policy import load_policy

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference-python", default=os.environ.get("VISTA_OPENVLA_PYTHON"))
    parser.add_argument("--openvla-src", type=Path, default=os.environ.get("VISTA_OPENVLA_SRC"))
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()
    if not args.reference_python or not args.openvla_src:
        print("skipped: needs OpenVLA's pinned stack and its source (--reference-python, --openvla-src; see the docstring)")
        return
    torch.set_num_threads(2)
    snapshot = write_snapshot(HERE / "snapshot")
    loop = load_policy(snapshot, suite="libero_spatial")
    compiled = load_policy(snapshot, suite="libero_spatial")
    start = time.perf_counter()
    assert compiled.compile_decoding()
    compiled.warm_decoding(1)
    compile_seconds = time.perf_counter() - start
    reference = Reference(args.reference_python, snapshot, args.openvla_src)
    sides = {
        "OpenVLA's predict_action (transformers 4.40, torch 2.2)": reference,
        "ours, reference loop": ours(loop),
        "ours, compiled step": ours(compiled),
    }
    times: dict[str, list[float]] = {name: [] for name in sides}
    actions: dict[str, list[np.ndarray]] = {name: [] for name in sides}
    for side in sides.values():  # one untimed call each: first-call costs are not per-action costs
        side(10_000)
    for seed in range(args.rounds):
        for name, side in sides.items():
            seconds, action = side(seed)
            times[name].append(seconds)
            actions[name].append(action)
    reference.close()
    base = statistics.median(times[next(iter(sides))])
    theirs = actions[next(iter(sides))]
    rows = []
    for name in sides:
        median = statistics.median(times[name])
        same = sum(np.allclose(a, b, atol=1e-5) for a, b in zip(actions[name], theirs))
        rows.append(f"| {name} | {median * 1000:.1f} | {base / median:.2f}x | {same}/{args.rounds} |")
    write_section(
        "predict_vs_openvla",
        "\n".join(
            [
                "## Batch-1 prediction against OpenVLA's own (`python benchmarks/predict_vs_openvla.py --reference-python /tmp/refenv/bin/python --openvla-src DIR`)\n",
                f"{machine()}; both sides 2 torch threads, called in turn for {args.rounds} rounds; a tiny snapshot in the released "
                "layout (toy towers, a 2-layer Llama of width 64, a Llama-sized tokenizer, float32). One action: the "
                "frame preprocessed, the prompt, 7 greedy tokens, un-normalised. "
                f"The compiled step was compiled once before the rounds ({compile_seconds:.0f} s).\n",
                "| prediction | ms per action (median) | speed against OpenVLA's | actions equal to OpenVLA's |",
                "|---|---:|---:|---:|",
                *rows,
            ]
        )
        + "\n",
    )


if __name__ == "__main__":
    main()
