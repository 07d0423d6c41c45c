"""LoRA adapters through peft (r=32, alpha=min(r, 16), dropout 0, every linear layer of the LM)."""

from __future__ import annotations

from omegaconf import DictConfig
from peft import LoraConfig, get_peft_model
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
