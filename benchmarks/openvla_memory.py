"""Memory per device of each stage for OpenVLA-7B at the paper's per-device batches, from the meta-device model
(no weights), and the same figures measured on prismatic_tiny against their estimate.
Usage: python benchmarks/openvla_memory.py
"""

from __future__ import annotations

from pathlib import Path

import torch
from common import ROOT, machine, tiny_stage0, write_section
from omegaconf import OmegaConf

GB = 2**30
OPENVLA_7B = {
    "model_type": "openvla",
    "use_fused_vision_backbone": True,
    "arch_specifier": "no-align+fused-gelu-mlp",
    "image_sizes": [224, 224],
    "timm_model_ids": ["vit_large_patch14_reg4_dinov2.lvd142m", "vit_so400m_patch14_siglip_224"],
    "text_config": {"model_type": "llama", "vocab_size": 32064, "pad_token_id": 32000},
}
# (stage, what, global batch, GPUs) from the paper's appendix table (LIBERO); per-device batch = global / GPUs
PAPER = [  # (the stage's LightningModule, the row, global batch, GPUs)
    ("SFTModule", "Stage 0 (SFT)", 128, 8),
    ("TrackDPOModule", "Stage 1 (track DPO)", 16, 4),
    ("DistillModule", "Stage 2 (distillation)", 96, 8),
    ("DistillModule", "Stage 2, OFT student (CALVIN)", 64, 8),
]
PROMPT_TOKENS = 24  # "In: What 8 step actions should the robot take to <a LIBERO task>?\nOut: " in Llama tokens, about


def lora(name: str):
    return OmegaConf.load(ROOT / "conf" / "model" / "lora" / f"{name}.yaml")


def seven_b_rows() -> list[str]:
    from vista_exp import stages
    from vista_exp.models.checkpoint import build_from_config
    from vista_exp.models.memory import estimate

    model = build_from_config(OPENVLA_7B, Path("."), 32001)
    seq = 1 + 256 + PROMPT_TOKENS + 56 + 1
    rows = []
    for module, what, global_batch, gpus in PAPER:
        e = estimate(model, getattr(stages, module).trained_passes, global_batch // gpus, seq, lora("all_linear"), torch.bfloat16)
        rows.append(
            f"| {what} | {global_batch} / {gpus} = {global_batch // gpus} | {e.parameters / GB:.1f} | {e.adapter / GB:.2f} | "
            f"{(e.gradients + e.optimizer) / GB:.2f} | {e.activations / GB:.1f} | {e.total / GB:.1f} |"
        )
    return rows


def tiny_rows() -> list[str]:
    from vista_exp.data.samples import collate
    from vista_exp.models.memory import estimate, saved_activation_bytes

    rows = []
    plain = tiny_stage0(32, "model=prismatic_tiny")[1].llava  # the estimate reads shapes from the model without adapter
    for name in ("all_linear", "lm_only"):
        _, vla, dm = tiny_stage0(32, "model=prismatic_tiny", f"model/lora={name}")
        vla.train()
        batch = collate([dm.train_set[i] for i in range(8)], vla.tokenizer.pad_id)
        seq = batch["input_ids"].shape[1]
        activations = saved_activation_bytes(lambda: vla.loss(batch))
        named = list(vla.backbone.named_parameters())
        params = sum(p.numel() for n, p in named if "lora_" not in n) * 4
        adapter = sum(p.numel() for n, p in named if "lora_" in n) * 4
        e = estimate(plain, 1, 8, seq, lora(name), torch.float32)
        rows.append(
            f"| prismatic_tiny, LoRA {name}, SFT, batch 8 x {seq} tokens | {params} / {e.parameters} | "
            f"{adapter} / {e.adapter} | {activations} / {e.activations} | {e.activations / activations:.2f} |"
        )
    return rows


def main() -> None:
    torch.set_num_threads(2)
    md = [
        "## OpenVLA-7B memory per device (`python benchmarks/openvla_memory.py`)",
        "",
        "From the meta-device model, no weights: bf16 weights and activations, LoRA all_linear (r = 32) in float32 with "
        "float32 gradients and Adam moments, no activation checkpointing; sequences of 1 + 256 patches + "
        f"~{PROMPT_TOKENS} prompt tokens + 56 actions + </s>. Stage 1 counts two trained passes (chosen and rejected "
        "without prefix sharing); the reference and the teacher keep nothing for backward. GiB.",
        "",
        "| stage | per-device batch (global / GPUs) | parameters | adapter | grads + Adam | activations | total |",
        "|---|---|---:|---:|---:|---:|---:|",
        *seven_b_rows(),
        "",
        f"Measured against the estimate on prismatic_tiny (float32; bytes; activations = distinct tensors autograd "
        f"saves in one training forward); {machine()}.",
        "",
        "| model, stage | parameters measured / estimated | adapter measured / estimated | activations measured / estimated | estimate / measured |",
        "|---|---:|---:|---:|---:|",
        *tiny_rows(),
    ]
    write_section("openvla_memory", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
