"""OpenVLA's Prismatic VLM on transformers 5, without remote code: the fused DINOv2 + SigLIP backbone, the
fused GELU projector and Llama-2, assembled as a transformers `LlavaForConditionalGeneration`.

Llava already does what Prismatic does around the towers: the image placeholders after <s> are replaced
by the projected patch features, and the language model runs causally over [<s>, patches, prompt, ...].
So the Llava's vision tower and projector are swapped for OpenVLA's (facts section 10):

    pixel_values [B, 6, S, S]: the DINOv2 view (channels 0-2, ImageNet normalisation) and the SigLIP view
    (3-5, mean = std = 0.5) of the same resized image
    -> each tower's second-to-last block, patch tokens only -> concatenated [B, 256, 1024 + 1152 = 2176]
    -> fc1 2176 -> 8704, GELU, fc2 -> 4096, GELU, fc3 -> 4096      (the projector, with biases)
    -> LlamaForCausalLM's decoder (embeddings padded to 32064 rows) and its untied lm_head.

`model=openvla_7b` loads a released snapshot (checkpoint.py); `model=prismatic_tiny` is the same code at
toy size, random or loaded from a tiny checkpoint in the released layout.
"""

from __future__ import annotations

import torch
from omegaconf import DictConfig
from torch import nn
from transformers import LlamaConfig, LlavaConfig, LlavaForConditionalGeneration, SiglipVisionConfig
from transformers.modeling_outputs import BaseModelOutputWithPooling

from vista_exp.models.vit import ViT, ViTSpec

# DINOv2's ImageNet statistics as the released processor stores them (rounded to bf16), then SigLIP's
DINO_MEAN, DINO_STD = (0.484375, 0.455078125, 0.40625), (0.228515625, 0.2236328125, 0.224609375)
SIGLIP_MEAN, SIGLIP_STD = (0.5, 0.5, 0.5), (0.5, 0.5, 0.5)


class FusedVisionTower(nn.Module):
    """forward(pixel_values [B, 6, S, S]) -> hidden_states = (features [B, P, d1 + d2],), as Llava reads them."""

    def __init__(self, featurizer: ViTSpec, fused: ViTSpec):
        super().__init__()
        if featurizer.patches != fused.patches:
            raise ValueError(f"the towers give {featurizer.patches} and {fused.patches} patches; fusing needs the same grid")
        self.featurizer, self.fused_featurizer = ViT(featurizer), ViT(fused)

    @property
    def dtype(self) -> torch.dtype:
        return self.featurizer.pos_embed.dtype

    @property
    def feature_dim(self) -> int:
        return self.featurizer.spec.dim + self.fused_featurizer.spec.dim

    def forward(self, pixel_values: torch.Tensor, **kwargs) -> BaseModelOutputWithPooling:
        features = torch.cat([self.featurizer(pixel_values[:, :3]), self.fused_featurizer(pixel_values[:, 3:])], -1)
        return BaseModelOutputWithPooling(last_hidden_state=features, hidden_states=(features,))


class FusedGeluProjector(nn.Module):
    """[B, P, vision_dim] -> [B, P, llm_dim]: fc1 (4x vision_dim), GELU, fc2, GELU, fc3 (OpenVLA's
    "no-align+fused-gelu-mlp")."""

    def __init__(self, vision_dim: int, llm_dim: int):
        super().__init__()
        self.fc1, self.fc2, self.fc3 = (
            nn.Linear(vision_dim, 4 * vision_dim),
            nn.Linear(4 * vision_dim, llm_dim),
            nn.Linear(llm_dim, llm_dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc3(nn.functional.gelu(self.fc2(nn.functional.gelu(self.fc1(x)))))


def vit_spec(node: DictConfig | dict, image_size: int) -> ViTSpec:
    """A tower spec from config keys (dim, depth, heads, mlp, patch, class_token, reg_tokens, layer_scale,
    no_embed_class, attn_pool)."""
    fields = {
        k: node[k]
        for k in ("dim", "depth", "heads", "mlp", "patch", "class_token", "reg_tokens", "layer_scale", "no_embed_class", "attn_pool")
        if k in node
    }
    return ViTSpec(**{k: (bool(v) if isinstance(v, bool) else int(v)) for k, v in fields.items()}, image_size=image_size)


def build_llava(
    featurizer: ViTSpec, fused: ViTSpec, text: LlamaConfig, image_token_id: int, attn_implementation: str = "sdpa"
) -> LlavaForConditionalGeneration:
    """The assembled model (on the current default device: `torch.device("meta")` builds it without memory)."""
    # Llava builds a vision tower from vision_config before ours replaces it: make that one as small as possible
    placeholder = SiglipVisionConfig(
        hidden_size=8,
        intermediate_size=8,
        num_hidden_layers=1,
        num_attention_heads=1,
        image_size=featurizer.patch,
        patch_size=featurizer.patch,
    )
    config = LlavaConfig(
        vision_config=placeholder,
        text_config=text,
        image_token_index=image_token_id,
        image_seq_length=featurizer.patches,
        vision_feature_select_strategy="full",
        vision_feature_layer=-1,
        projector_hidden_act="gelu",
        tie_word_embeddings=False,
    )
    config._attn_implementation = attn_implementation
    model = LlavaForConditionalGeneration(config)
    tower = FusedVisionTower(featurizer, fused)
    model.model.vision_tower = tower
    model.model.multi_modal_projector = FusedGeluProjector(tower.feature_dim, text.hidden_size)
    return model


def unused_prefixes(model: nn.Module) -> list[str]:
    """Module-name prefixes (in `model`) of the stored-but-never-run tower parts: they stay frozen and get no
    adapter, so no trainable parameter is left without a gradient (DDP refuses those)."""
    return [f"{prefix}.{name}." for prefix, module in model.named_modules() if isinstance(module, ViT) for name in module.unused_names()]
