# OpenVLA's Prismatic architecture at the cpu profile's size (the tiny model's Llama, two narrower towers): the
# backbone of the project's own pretrained prior (experiments/metaworld_prior), random (path null) or loaded from
# a snapshot folder in the released layout (model.path=<the prior>).
defaults:                       # this file first, then the optional adapter from model/lora/
  - schema/prismatic@_here_     # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_
  - lora: null                  # null = full fine-tuning; all_linear / lm_only = LoRA

name: prismatic                 # the backbone family (reports and the snapshot checks name it)
builder: vista_exp.models.backbones.build_prismatic   # the function that builds it: (model config, tokenizer) -> (model, BackboneSpec)
path: null                      # a snapshot folder in OpenVLA's released layout (the prior); null = random weights from the sizes below
dtype: float32                  # weight dtype when loading a snapshot
image_size: 64                  # input side in pixels (the cpu profile's); a multiple of both towers' patch size
gradient_checkpointing: false   # recompute each block's activations in the backward (less memory, ~1/3 more compute)
attn_implementation: sdpa       # the LM's attention kernel
vocab_size: null                # word vocabulary size when path is null; null = smallest multiple of 64 holding the words and bins
vision:                         # the two towers (timm semantics, see vista_exp/models/vit.py), each half the tiny SigLIP's width
  featurizer:                   # DINOv2-style: a class token, register tokens, LayerScale, positions for patches only
    dim: 96                     # width
    depth: 4                    # blocks (features come from the second-to-last)
    heads: 2                    # attention heads
    mlp: 384                    # MLP width
    patch: 16                   # patch side in pixels: 16 patches at 64 px, as the tiny model's tower
    class_token: true           # a class token in front of the patches
    reg_tokens: 4               # register tokens after the class token
    layer_scale: true           # LayerScale (ls1/ls2.scale_factor) on both residual branches
    no_embed_class: true        # position embeddings for the patches only
    attn_pool: false            # no pooling head
  fused_featurizer:             # SigLIP-style: no prefix tokens, no LayerScale, an (unused) attention-pool head
    dim: 96                     # width
    depth: 4                    # blocks (features come from the second-to-last)
    heads: 2                    # attention heads
    mlp: 384                    # MLP width
    patch: 16                   # patch side in pixels (both towers see the same patch grid)
    class_token: false          # no class token
    reg_tokens: 0               # no register tokens
    layer_scale: false          # no LayerScale
    no_embed_class: false       # positions for every token (there are only patches)
    attn_pool: true             # the attention-pool head the released layout stores (never run)
text:                           # the Llama language model (when path is null): the tiny model's
  hidden_size: 256              # width
  intermediate_size: 688        # MLP width
  num_layers: 4                 # depth
  num_heads: 4                  # attention heads
  num_kv_heads: 4               # key/value heads
  max_positions: 512            # longest sequence (image tokens + prompt + actions)
lora: null                      # filled by the model/lora group when chosen; null trains every weight
