"""LoRA adapters through peft, as OpenVLA applies them: r = 32, alpha = min(r, 16), dropout 0, gaussian init.

`target_modules` is a regex over module names (`model/lora=lm_only`: the LM's linear layers) or
`all_linear` (`model/lora=all_linear`, OpenVLA's setting): every nn.Linear of the whole VLA, the vision
towers, projector, LM and lm_head, except the modules that never run (the Prismatic towers' last block
and pool head, the tiny SigLIP tower's pooling head), which would be trainable parameters without a
gradient. Merging an adapter into its parent happens in float32, one layer at a time, and is cast back
(merging in bf16 is known to destroy most of a fine-tuned OpenVLA's success; a float32 copy of the whole
7B model would take 30 GB).
"""

from __future__ import annotations

import re

import torch
from omegaconf import DictConfig
from peft import LoraConfig, PeftModel, get_peft_model
from torch import nn

ALL_LINEAR = "all_linear"
MERGE_ROWS = 1024  # weight rows merged in float32 at once (OpenVLA-7B's largest layer: 32064 rows of 4096)


def never_run(model: nn.Module) -> list[str]:
    """Name prefixes of modules that are in the model but never in its forward pass."""
    from vista_exp.models.prismatic import unused_prefixes

    prefixes = unused_prefixes(model)
    for name, module in model.named_modules():
        if name.endswith("vision_tower") and hasattr(module, "head") and hasattr(module, "post_layernorm"):
            prefixes += [f"{name}.head.", f"{name}.post_layernorm."]  # transformers' SigLIP: the pool head is unused
    return prefixes


def target_modules(model: nn.Module, spec: str, unused: tuple[str, ...] = ()) -> list[str] | str:
    """peft's target_modules for `spec`: the regex itself, or the explicit all_linear list.
    unused: more module-name prefixes that do not run with the chosen head (the OFT head: "lm_head.")."""
    skip = never_run(model) + list(unused)
    if spec != ALL_LINEAR:
        return (
            [name for name, _ in model.named_modules() if re.fullmatch(spec, name) and not any((name + ".").startswith(p) for p in skip)]
            if unused
            else spec
        )
    return [
        name
        for name, module in model.named_modules()
        if isinstance(module, nn.Linear) and not any((name + ".").startswith(p) for p in skip)
    ]


def lora_config(cfg: DictConfig, model: nn.Module, unused: tuple[str, ...] = ()) -> LoraConfig:
    return LoraConfig(
        r=int(cfg.r),
        lora_alpha=int(cfg.alpha),
        lora_dropout=float(cfg.dropout),
        target_modules=target_modules(model, str(cfg.target_modules), unused),
        bias="none",
        init_lora_weights="gaussian",
    )


def apply_lora(model: nn.Module, cfg: DictConfig | None, unused: tuple[str, ...] = ()) -> nn.Module:
    """Wrap `model` with a fresh adapter (only the adapter trains); None trains every weight that runs.
    unused: module-name prefixes that never run with the chosen head; they get no adapter and stay frozen (an
    adapter there would be switched back to trainable by peft whenever the adapter is re-enabled)."""
    skip = never_run(model) + list(unused)
    if cfg is None:
        for name, p in model.named_parameters():
            p.requires_grad_(not any(name.startswith(s) for s in skip))
        return model
    return get_peft_model(model, lora_config(cfg, model, unused))


def merge_adapter(model: nn.Module) -> nn.Module:
    """Fold a peft adapter into its base weights in float32, one layer at a time, each cast back to its dtype
    (the same numbers as converting the whole model to float32, merging and casting back, without a float32
    copy of the whole model: OpenVLA-7B's is 30 GB); a model without an adapter is returned as it is."""
    if not isinstance(model, PeftModel):
        return model
    from peft.tuners.lora import LoraLayer

    layers = [m for m in model.modules() if isinstance(m, LoraLayer)]
    widest = max((layer.get_base_layer().weight.shape[1] for layer in layers), default=0)
    # two float32 blocks reused for every layer: per-block tensors would leave the allocator holding freed blocks
    # (0.45 GiB more at the peak of OpenVLA-7B's merge)
    block, delta = torch.empty(2, MERGE_ROWS * widest, dtype=torch.float32)
    with torch.no_grad():
        for layer in layers:
            fold(layer, block, delta)
    return model.unload()


def fold(layer, block: torch.Tensor, delta: torch.Tensor) -> None:
    """One LoRA layer's adapters added to its base weight, MERGE_ROWS rows at a time in float32 in the buffers
    block and delta (flat, at least MERGE_ROWS x in_features each), each block cast back to the weight's dtype."""
    adapters = [a for a in layer.active_adapters if a in layer.lora_A]
    if any(a in layer.lora_variant or layer.lora_bias[a] for a in adapters):
        raise ValueError("merge_adapter folds plain LoRA only (no DoRA-style variants, no LoRA bias)")
    weight = layer.get_base_layer().weight.data
    factors = []
    for adapter in adapters:
        a, b = layer.lora_A[adapter].weight.float(), layer.lora_B[adapter].weight.float()
        # the rows of the weight's delta: b @ a, or its transpose (a^T @ b^T) for a fan-in-fan-out layer
        factors.append((a.T, b.T, layer.scaling[adapter]) if layer.fan_in_fan_out else (b, a, layer.scaling[adapter]))
    for start in range(0, weight.shape[0], MERGE_ROWS):  # a few rows in float32 at a time, not the whole layer
        part = weight[start : start + MERGE_ROWS]
        rows = block[: part.numel()].view(part.shape).copy_(part)
        for left, right, scaling in factors:
            change = torch.matmul(left[start : start + MERGE_ROWS], right, out=delta[: part.numel()].view(part.shape))
            rows += change.mul_(scaling)
        part.copy_(rows)


def next_stage_adapter(model: nn.Module, cfg: DictConfig, unused: tuple[str, ...] = ()) -> PeftModel:
    """The previous stage's weights (its adapter merged) with a fresh adapter: the only weights that train.
    With the adapter disabled the model is exactly the previous stage (Stage 1's reference, Stage 2's teacher)."""
    if cfg is None:
        raise ValueError("stages after Stage 0 always train a LoRA adapter; stage.lora must be set")
    base = merge_adapter(model)
    for p in base.parameters():
        p.requires_grad_(False)
    return get_peft_model(base, lora_config(cfg, base, unused))
