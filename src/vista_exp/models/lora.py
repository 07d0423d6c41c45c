"""LoRA adapters through peft (r=32, alpha=min(r, 16), dropout 0, every linear layer of the LM)."""

from __future__ import annotations

from omegaconf import DictConfig
from peft import LoraConfig, PeftModel, get_peft_model
from torch import nn


def lora_config(cfg: DictConfig) -> LoraConfig:
    return LoraConfig(r=int(cfg.r), lora_alpha=int(cfg.alpha), lora_dropout=float(cfg.dropout),
                      target_modules=str(cfg.target_modules), bias="none")


def apply_lora(model: nn.Module, cfg: DictConfig | None) -> nn.Module:
    """Wrap `model` with a fresh adapter (only the adapter trains); None leaves every weight trainable."""
    if cfg is None:
        for p in model.parameters():
            p.requires_grad_(True)
        return model
    return get_peft_model(model, lora_config(cfg))


def merge_adapter(model: nn.Module) -> nn.Module:
    """Fold a peft adapter into its base weights (in the weights' own dtype: keep them float32, a low-precision
    merge is known to hurt); a model without an adapter is returned as it is."""
    if isinstance(model, PeftModel):
        return model.merge_and_unload()
    return model


def next_stage_adapter(model: nn.Module, cfg: DictConfig) -> PeftModel:
    """The previous stage's weights (its adapter merged) with a fresh adapter: the only weights that train.
    With the adapter disabled the model is exactly the previous stage (Stage 1's reference, Stage 2's teacher)."""
    if cfg is None:
        raise ValueError("stages after Stage 0 always train a LoRA adapter; stage.lora must be set")
    base = merge_adapter(model)
    for p in base.parameters():
        p.requires_grad_(False)
    return get_peft_model(base, lora_config(cfg))
