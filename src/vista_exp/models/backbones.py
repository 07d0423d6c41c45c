"""Backbones: transformers' LlavaForConditionalGeneration (a vision tower + projector + causal LM).

`tiny` is built from config with random weights (a small SigLIP tower and a small Llama) so that
the whole pipeline runs on a CPU. Every backbone declares how many image tokens it produces and
how its pixels are normalized, which is all the sample code needs to know about it.
"""

from __future__ import annotations

from dataclasses import dataclass

from omegaconf import DictConfig
from transformers import (
    LlamaConfig,
    LlavaConfig,
    LlavaForConditionalGeneration,
    SiglipVisionConfig,
)

from vista_exp.errors import VistaError


@dataclass
class BackboneSpec:
    """What the sample code needs to feed a backbone."""

    image_size: int
    n_image_tokens: int
    pixel_mean: tuple[float, float, float]
    pixel_std: tuple[float, float, float]


def tiny_spec(cfg: DictConfig) -> BackboneSpec:
    size, patch = int(cfg.image_size), int(cfg.vision.patch_size)
    if size < patch or size % patch:
        raise VistaError(f"model.image_size={size} is not a multiple of the vision tower's patch size {patch}",
                         f"use an image size divisible by {patch} (e.g. {max(patch, size - size % patch)} or {size - size % patch + patch})")
    return BackboneSpec(size, (size // patch) ** 2, tuple(cfg.pixel_mean), tuple(cfg.pixel_std))


def build_tiny_llava(cfg: DictConfig, vocab_size: int, pad_id: int, bos_id: int, eos_id: int,
                     image_id: int) -> tuple[LlavaForConditionalGeneration, BackboneSpec]:
    """A randomly initialised Llava from `model=tiny` config (vocabulary from the word tokenizer)."""
    spec = tiny_spec(cfg)
    v, t = cfg.vision, cfg.text
    vision = SiglipVisionConfig(hidden_size=v.hidden_size, intermediate_size=v.intermediate_size,
                                num_hidden_layers=v.num_layers, num_attention_heads=v.num_heads,
                                image_size=spec.image_size, patch_size=v.patch_size)
    text = LlamaConfig(vocab_size=vocab_size, hidden_size=t.hidden_size, intermediate_size=t.intermediate_size,
                       num_hidden_layers=t.num_layers, num_attention_heads=t.num_heads,
                       num_key_value_heads=t.num_kv_heads, max_position_embeddings=t.max_positions,
                       pad_token_id=pad_id, bos_token_id=bos_id, eos_token_id=eos_id, tie_word_embeddings=False)
    config = LlavaConfig(vision_config=vision, text_config=text, image_token_index=image_id,
                         image_seq_length=spec.n_image_tokens, vision_feature_select_strategy="full",
                         vision_feature_layer=-1, projector_hidden_act="gelu")
    config._attn_implementation = cfg.attn_implementation
    return LlavaForConditionalGeneration(config), spec


def build_backbone(cfg: DictConfig, tokenizer) -> tuple[LlavaForConditionalGeneration, BackboneSpec]:
    if cfg.name == "tiny":
        return build_tiny_llava(cfg, tokenizer.vocab_size, tokenizer.pad_id, tokenizer.bos_id,
                                tokenizer.eos_id, tokenizer.image_id)
    raise VistaError(f"unknown backbone model.name={cfg.name!r}", "use model=tiny")
