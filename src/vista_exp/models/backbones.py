"""Backbones: transformers' LlavaForConditionalGeneration (a vision tower + projector + causal LM).

`tiny` is built from config with random weights (a small SigLIP tower and a small Llama) so that
the whole pipeline runs on a CPU. `prismatic` is OpenVLA's architecture (models/prismatic.py): the
released OpenVLA-7B from `model.path` (`model=openvla_7b`), or the same code at toy size
(`model=prismatic_tiny`, random or from a tiny snapshot). Every backbone declares how many image tokens
it produces and how its pixels are resized and normalized, which is all the sample code needs to know.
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
    pixel_mean: tuple[float, ...]  # 3 values per view: Prismatic feeds two views (DINOv2's, SigLIP's) as 6 channels
    pixel_std: tuple[float, ...]
    resize: str = "area"  # area (OpenCV) | bicubic (PIL, antialiased: OpenVLA's "resize-naive")


def tiny_spec(cfg: DictConfig) -> BackboneSpec:
    size, patch = int(cfg.image_size), int(cfg.vision.patch_size)
    if size < patch or size % patch:
        raise VistaError(
            f"model.image_size={size} is not a multiple of the vision tower's patch size {patch}",
            f"use an image size divisible by {patch} (e.g. {max(patch, size - size % patch)} or {size - size % patch + patch})",
        )
    return BackboneSpec(size, (size // patch) ** 2, tuple(cfg.pixel_mean), tuple(cfg.pixel_std))


def build_tiny_llava(
    cfg: DictConfig, vocab_size: int, pad_id: int, bos_id: int, eos_id: int, image_id: int
) -> tuple[LlavaForConditionalGeneration, BackboneSpec]:
    """A randomly initialised Llava from `model=tiny` config (vocabulary from the word tokenizer)."""
    spec = tiny_spec(cfg)
    v, t = cfg.vision, cfg.text
    vision = SiglipVisionConfig(
        hidden_size=v.hidden_size,
        intermediate_size=v.intermediate_size,
        num_hidden_layers=v.num_layers,
        num_attention_heads=v.num_heads,
        image_size=spec.image_size,
        patch_size=v.patch_size,
    )
    text = LlamaConfig(
        vocab_size=vocab_size,
        hidden_size=t.hidden_size,
        intermediate_size=t.intermediate_size,
        num_hidden_layers=t.num_layers,
        num_attention_heads=t.num_heads,
        num_key_value_heads=t.num_kv_heads,
        max_position_embeddings=t.max_positions,
        pad_token_id=pad_id,
        bos_token_id=bos_id,
        eos_token_id=eos_id,
        tie_word_embeddings=False,
    )
    config = LlavaConfig(
        vision_config=vision,
        text_config=text,
        image_token_index=image_id,
        image_seq_length=spec.n_image_tokens,
        vision_feature_select_strategy="full",
        vision_feature_layer=-1,
        projector_hidden_act="gelu",
    )
    config._attn_implementation = cfg.attn_implementation
    return LlavaForConditionalGeneration(config), spec


def torch_dtype(name: str):
    """model.dtype: auto = bfloat16 with CUDA (what OpenVLA trains in), float32 on a CPU."""
    import torch

    if name == "auto":
        return torch.bfloat16 if torch.cuda.is_available() else torch.float32
    if name not in ("float32", "bfloat16", "float16"):
        raise VistaError(f"model.dtype={name!r} is not a weight dtype", "use auto, float32, bfloat16 or float16")
    return getattr(torch, name)


def build_prismatic(cfg: DictConfig, tokenizer) -> tuple[LlavaForConditionalGeneration, BackboneSpec]:
    """OpenVLA's Prismatic: loaded from the snapshot at model.path, or random from the config's tower and LM sizes."""
    import torch

    from vista_exp.models.prismatic import DINO_MEAN, DINO_STD, SIGLIP_MEAN, SIGLIP_STD, build_llava, vit_spec

    attn = str(cfg.attn_implementation)
    if not cfg.get("path") and cfg.get("vision") is None:
        raise VistaError(
            "model=openvla_7b loads released weights, and model.path is not set",
            "download the snapshot (openvla/openvla-7b or a fine-tuned release) where there is network access "
            "and set model.path=<its local folder>",
        )
    if cfg.get("path"):
        from pathlib import Path

        from vista_exp.models.checkpoint import load_released, read_config

        config = read_config(Path(str(cfg.path)))
        size, rows = int((config.get("image_sizes") or [224])[0]), int((config.get("text_config") or {}).get("vocab_size", 32000))
        if tokenizer.image_id >= rows:
            raise VistaError(
                f"the tokenizer has {tokenizer.image_id} tokens but the checkpoint's embedding only {rows} rows",
                "use the tokenizer files that came with the snapshot's weights",
            )
        if int(cfg.image_size) != size:
            raise VistaError(
                f"model.image_size={cfg.image_size} but the checkpoint at '{cfg.path}' takes {size}-px images",
                f"set model.image_size={size}",
            )
        model = load_released(str(cfg.path), tokenizer.image_id, torch_dtype(str(cfg.dtype)), attn=attn)
    else:
        size, t = int(cfg.image_size), cfg.text
        featurizer, fused = vit_spec(cfg.vision.featurizer, size), vit_spec(cfg.vision.fused_featurizer, size)
        for name, s in (("featurizer", featurizer), ("fused_featurizer", fused)):
            if size % s.patch:
                raise VistaError(
                    f"model.image_size={size} is not a multiple of the {name}'s patch size {s.patch}",
                    f"use an image size divisible by {s.patch}",
                )
        text = LlamaConfig(
            vocab_size=tokenizer.vocab_size,
            hidden_size=t.hidden_size,
            intermediate_size=t.intermediate_size,
            num_hidden_layers=t.num_layers,
            num_attention_heads=t.num_heads,
            num_key_value_heads=t.num_kv_heads,
            max_position_embeddings=t.max_positions,
            pad_token_id=tokenizer.pad_id,
            bos_token_id=tokenizer.bos_id,
            eos_token_id=tokenizer.eos_id,
            rms_norm_eps=1e-6,
            tie_word_embeddings=False,
        )
        # random weights are made in the weight dtype directly (a 7B model in float32 first would need twice the memory)
        previous = torch.get_default_dtype()
        torch.set_default_dtype(torch_dtype(str(cfg.get("dtype") or "float32")))
        try:
            model = build_llava(featurizer, fused, text, tokenizer.image_id, attn)
        finally:
            torch.set_default_dtype(previous)
    patches = model.model.vision_tower.featurizer.spec.patches
    return model, BackboneSpec(size, patches, DINO_MEAN + SIGLIP_MEAN, DINO_STD + SIGLIP_STD, resize="bicubic")


def build_tiny(cfg: DictConfig, tokenizer) -> tuple[LlavaForConditionalGeneration, BackboneSpec]:
    """model=tiny: a random Llava from the config's sizes, over the tokenizer's vocabulary."""
    return build_tiny_llava(cfg, tokenizer.vocab_size, tokenizer.pad_id, tokenizer.bos_id, tokenizer.eos_id, tokenizer.image_id)


def build_backbone(cfg: DictConfig, tokenizer) -> tuple[LlavaForConditionalGeneration, BackboneSpec]:
    """The backbone the model config names: model.builder, a function (model config, tokenizer) -> (a
    Llava-style model, its BackboneSpec), e.g. vista_exp.models.backbones.build_prismatic."""
    from vista_exp.plugins import located

    builder = located(cfg.builder, "model.builder", "a backbone builder function", "vista_exp.models.backbones.build_prismatic", callable)
    return builder(cfg, tokenizer)
