"""The VLA (backbone + head), its backbones, LoRA and policy save/load."""

from vista_exp.models.policy import build_tokenizer, build_vla, load_policy, save_policy
from vista_exp.models.vla import VLA

__all__ = ["VLA", "build_tokenizer", "build_vla", "load_policy", "save_policy"]
