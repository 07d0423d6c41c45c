"""OpenVLA-7B at its real size on a machine without a GPU: write, load, predict, merge and round-trip a
random-weight snapshot in the released layout (bf16, 3 shards with their index, a Llama-sized tokenizer,
dataset_statistics.json), each phase in its own process with its wall time and peak RSS.

Phases (each kept in benchmarks/out/openvla_7b_cpu/<phase>.json once finished, so a killed run resumes):
  write   : save_released of the random model: 7,541,237,184 parameters, 15,082,474,368 bytes of bf16
  predict : load_policy of the snapshot (the weights in the dtype they were released in), then one greedy
            predict_action at batch 1 on a 224 px frame (the released OpenVLA's H = 1 chunk of 7 tokens)
  merge   : the backbone as `model=openvla_7b model.path=` loads it (bf16), a LoRA all_linear adapter with
            random weights, merge_adapter (float32 one layer at a time, cast back); 3 sampled layers against a
            float32 merge of the same layer
  roundtrip: save_released of the loaded model, then load_released of that copy: tensor for tensor equal to
            the original files

Usage: python benchmarks/openvla_7b_cpu.py [--phases write predict merge roundtrip] [--folder DIR]
The snapshot (15 GB) and its round-trip copy go under --folder (default benchmarks/out/openvla_7b_cpu/);
a phase needs about 16 GB of RAM and the whole run 31 GB of disk.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

from common import OUT, machine, param_bytes, write_section
from openvla_memory import OPENVLA_7B
from test_prismatic import STATS

HERE = OUT / "openvla_7b_cpu"
GiB = 2**30
CONFIG = {  # OpenVLA-7B's config.json as released
    **OPENVLA_7B,
    "pad_token_id": 32000,
    "pad_to_multiple_of": 64,
    "n_action_bins": 256,
    "torch_dtype": "bfloat16",
}
SHARD_BYTES = 5_100_000_000  # three shards, as the release has
WORDS = "in what action should the robot take to pick up the black bowl between plate and ramekin place it on out".split()


def llama_sized_tokenizer():
    """A tokenizer of Llama-2's size: <unk> <s> </s>, 31,997 metaspace word pieces (the instruction's words among
    them) with "▁" at Llama-2's id 29871 (the id OpenVLA's predict_action appends), then <PAD> (id 32000), so
    action bins map to ids 31744..31999 as OpenVLA's do."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    SPACE = 29871
    vocab = {"<unk>": 0, "<s>": 1, "</s>": 2}
    for word in dict.fromkeys(WORDS):  # in order, once each
        vocab[f"▁{word}"] = len(vocab)
    filler = (f"▁w{i}" for i in range(32000))
    while len(vocab) < 32000:
        vocab["▁" if len(vocab) == SPACE else next(filler)] = len(vocab)
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Metaspace(replacement="▁", prepend_scheme="always")
    tok.decoder = decoders.Metaspace(replacement="▁", prepend_scheme="always")
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, bos_token="<s>", eos_token="</s>", unk_token="<unk>")
    fast.add_special_tokens({"pad_token": "<PAD>"})
    return fast


def random_model(image_token_id: int):
    """OpenVLA-7B's exact module tree in bf16, every parameter drawn N(0, 0.02) from one seeded generator."""
    import torch

    from vista_exp.models.checkpoint import build_from_config, reset_buffers

    model = build_from_config(CONFIG, Path("."), image_token_id).to(torch.bfloat16)
    model.to_empty(device="cpu")
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0.0, 0.02, generator=gen)
    reset_buffers(model, "cpu")
    return model


def phase_write(folder: Path) -> dict:
    from vista_exp.models.checkpoint import save_released
    from vista_exp.models.hf_tokenizer import HFTokenizer

    tok = llama_sized_tokenizer()
    probe = HERE / "tokenizer_probe"
    tok.save_pretrained(str(probe))
    image_id = HFTokenizer.from_folder(probe).image_id
    start = time.perf_counter()
    model = random_model(image_id)
    made = time.perf_counter() - start
    save_released(model, folder / "snapshot", CONFIG, tok, STATS, shard_bytes=SHARD_BYTES)
    files = sorted(p.name for p in (folder / "snapshot").glob("*.safetensors"))
    total = json.loads((folder / "snapshot" / "model.safetensors.index.json").read_text())["metadata"]["total_size"]
    params = sum(p.numel() for p in model.parameters())
    return {"shards": files, "bytes": total, "parameters": params, "random_weights_seconds": round(made, 1)}


def phase_predict(folder: Path) -> dict:
    import numpy as np
    import torch

    from vista_exp.models import load_policy

    torch.set_num_threads(2)
    start = time.perf_counter()
    policy = load_policy(folder / "snapshot", suite="libero_spatial")
    loaded = time.perf_counter() - start
    after_load = peak_rss()
    frame = np.random.default_rng(0).integers(0, 255, (224, 224, 3), dtype=np.uint8)
    start = time.perf_counter()
    action = policy.act([frame], ["pick up the black bowl between the plate and the ramekin and place it on the plate"])
    predicted = time.perf_counter() - start
    return {
        "load_seconds": round(loaded, 1),
        "rss_after_load_gib": round(after_load / GiB, 2),
        "dtype": str(next(policy.parameters()).dtype),
        "predict_seconds": round(predicted, 1),
        "action": [round(float(x), 4) for x in action.reshape(-1)],
        "finite": bool(np.isfinite(action).all()),
    }


def phase_merge(folder: Path) -> dict:
    import torch
    from omegaconf import OmegaConf
    from peft.tuners.lora import LoraLayer

    from vista_exp.models.backbones import build_backbone
    from vista_exp.models.hf_tokenizer import HFTokenizer
    from vista_exp.models.lora import MERGE_ROWS, apply_lora, merge_adapter
    from vista_exp.models.memory import PeakMemory

    torch.set_num_threads(2)
    snapshot = folder / "snapshot"
    root = Path(__file__).resolve().parents[1]
    model_cfg = OmegaConf.load(root / "conf" / "model" / "openvla_7b.yaml")
    model_cfg.path, model_cfg.dtype = str(snapshot), "bfloat16"
    lora = OmegaConf.load(root / "conf" / "model" / "lora" / "all_linear.yaml")
    start = time.perf_counter()
    backbone, _ = build_backbone(model_cfg, HFTokenizer.from_folder(snapshot))
    loaded = time.perf_counter() - start
    weights = param_bytes(backbone)
    peft = apply_lora(backbone, lora)
    adapter = sum(p.numel() * p.element_size() for n, p in peft.named_parameters() if "lora_" in n)
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for name, p in peft.named_parameters():
            if "lora_" in name:  # a trained adapter: non-zero B
                p.normal_(0.0, 0.02, generator=gen)
    layers = [(n, m) for n, m in peft.named_modules() if isinstance(m, LoraLayer)]
    sampled = [layers[0], layers[len(layers) // 2], layers[-1]]
    # each sampled layer's float32 merge rounded to bf16, as digests of MERGE_ROWS-row blocks: the check
    # below needs no copy of the layers (lm_head's would be 0.25 GiB), and the blocks are those merge_adapter folds
    references = {name: merged_digests(layer) for name, layer in sampled}
    before = peak_rss()
    memory = PeakMemory(cuda=False)  # the merge's own peak, from here
    start = time.perf_counter()
    merged = merge_adapter(peft)
    seconds = time.perf_counter() - start
    memory.mark("merge")
    during = memory.marks["merge_peak_gib"] * GiB
    modules = dict(merged.named_modules())
    equal = {}
    for name, digests in references.items():
        weight = modules[name.removeprefix("base_model.model.")].weight.detach()
        blocks = [block_digest(weight[i : i + MERGE_ROWS]) for i in range(0, len(weight), MERGE_ROWS)]
        equal[name.removeprefix("base_model.model.")] = digests == blocks
    return {
        "backbone_load_seconds": round(loaded, 1),
        "weights_gib": round(weights / GiB, 2),
        "adapter_gib": round(adapter / GiB, 2),
        "adapted_layers": len(layers),
        "rss_before_merge_gib": round(before / GiB, 2),
        "peak_during_merge_gib": round(during / GiB, 2),
        "merge_seconds": round(seconds, 1),
        "sampled_layers_equal_to_the_float32_merge_rounded_to_bf16": equal,
    }


def block_digest(rows) -> str:
    """sha256 of a tensor's bytes."""
    import hashlib

    import torch

    return hashlib.sha256(rows.contiguous().view(-1).view(torch.uint8).numpy().tobytes()).hexdigest()


def merged_digests(layer) -> list[str]:
    """Digests of the layer's weight plus its adapter's delta in float32, rounded to bf16, MERGE_ROWS rows at a time."""
    import torch

    from vista_exp.models.lora import MERGE_ROWS

    assert not layer.fan_in_fan_out  # every adapted layer of OpenVLA is an nn.Linear
    w = layer.get_base_layer().weight.detach()
    a, b = layer.lora_A["default"].weight.float(), layer.lora_B["default"].weight.float()
    out = []
    for i in range(0, len(w), MERGE_ROWS):
        rows = slice(i, i + MERGE_ROWS)
        out.append(block_digest((w[rows].float() + (b[rows] @ a) * layer.scaling["default"]).to(torch.bfloat16)))
    return out


def phase_roundtrip(folder: Path) -> dict:
    """The snapshot loaded, written again by save_released, and that copy loaded: each of its tensors against
    the original file's (one model in memory at a time, one original tensor read at a time)."""
    import shutil

    import torch

    from vista_exp.models.checkpoint import ShardReader, load_released, read_config, save_released, shard_files, to_ours
    from vista_exp.models.hf_tokenizer import HFTokenizer

    snapshot, copy = folder / "snapshot", folder / "roundtrip"
    tok = HFTokenizer.from_folder(snapshot)
    start = time.perf_counter()
    model = load_released(snapshot, tok.image_id, torch.bfloat16)
    save_released(model, copy, read_config(snapshot), shard_bytes=SHARD_BYTES)
    del model
    again = dict(load_released(copy, tok.image_id, torch.bfloat16).named_parameters())
    seconds = time.perf_counter() - start
    equal, compared = True, 0
    for file, names in shard_files(snapshot).items():
        with ShardReader(snapshot / file) as shard:
            for name in names:
                original = torch.empty(shard.shape(name), dtype=again[to_ours(name)].dtype)
                shard.read_into(name, original)
                equal &= torch.equal(original, again[to_ours(name)].data)
                compared += 1
    shutil.rmtree(copy)
    return {"seconds": round(seconds, 1), "tensors": compared, "equal": bool(equal and compared == len(again))}


PHASES = {"write": phase_write, "predict": phase_predict, "merge": phase_merge, "roundtrip": phase_roundtrip}


def peak_rss() -> int:
    """This process's peak resident set size in bytes since it started (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def child(phase: str, folder: Path) -> None:
    start = time.perf_counter()
    result = PHASES[phase](folder)
    result.update({"wall_seconds": round(time.perf_counter() - start, 1), "peak_rss_gib": round(peak_rss() / GiB, 2)})
    HERE.mkdir(parents=True, exist_ok=True)
    tmp = HERE / f".{phase}.json.tmp"
    tmp.write_text(json.dumps(result, indent=1))
    tmp.replace(HERE / f"{phase}.json")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--phases", nargs="+", default=list(PHASES), choices=list(PHASES))
    parser.add_argument("--folder", type=Path, default=HERE)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.folder)
        return
    for phase in args.phases:
        if (HERE / f"{phase}.json").exists():
            print(f"{phase}: done before ({HERE / f'{phase}.json'})", flush=True)
            continue
        print(f"{phase} ...", flush=True)
        subprocess.run([sys.executable, __file__, "--child", phase, "--folder", str(args.folder)], check=True)
        print(f"{phase}: {(HERE / f'{phase}.json').read_text()}", flush=True)
    done = {p: json.loads((HERE / f"{p}.json").read_text()) for p in PHASES if (HERE / f"{p}.json").exists()}
    rows = [f"| {p} | {r['wall_seconds']} | {r['peak_rss_gib']} | {describe(p, r)} |" for p, r in done.items()]
    write_section(
        "openvla_7b_cpu",
        "\n".join(
            [
                "## OpenVLA-7B on the CPU at its real size (`python benchmarks/openvla_7b_cpu.py`)\n",
                f"{machine()}; a random-weight snapshot in the released layout (bf16, 3 shards); each phase in its own process.\n",
                "| phase | wall s | peak RSS GiB | result |",
                "|---|---:|---:|---|",
                *rows,
            ]
        )
        + "\n",
    )


def describe(phase: str, r: dict) -> str:
    if phase == "write":
        return f"{r['parameters']:,} parameters, {r['bytes']:,} bytes in {len(r['shards'])} shards"
    if phase == "predict":
        return (
            f"loaded in {r['load_seconds']} s ({r['dtype']}, {r['rss_after_load_gib']} GiB), one greedy action in {r['predict_seconds']} s"
        )
    if phase == "merge":
        equal = r["sampled_layers_equal_to_the_float32_merge_rounded_to_bf16"]
        return (
            f"{r['adapted_layers']} adapted layers merged in {r['merge_seconds']} s over {r['weights_gib']} GiB of weights and a "
            f"{r['adapter_gib']} GiB float32 adapter; peak during the merge {r['peak_during_merge_gib']} GiB (before it: "
            f"{r['rss_before_merge_gib']}); {sum(equal.values())} of {len(equal)} sampled layers ({', '.join(equal)}) "
            "bit-identical to a float32 merge rounded to bf16"
        )
    return f"{r['tensors']} tensors, {'equal' if r['equal'] else 'NOT equal'} after save and load"


if __name__ == "__main__":
    main()
