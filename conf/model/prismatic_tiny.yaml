# OpenVLA's Prismatic architecture at toy size (fused DINOv2-style + SigLIP-style towers, fused GELU projector, Llama):
# the same code and checkpoint layout as openvla_7b, random (path null) or loaded from a tiny snapshot folder.
defaults:                       # this file first, then the optional adapter from model/lora/
  - schema/prismatic@_here_     # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_
  - lora: null                  # null = full fine-tuning (a random backbone); all_linear / lm_only = LoRA

name: prismatic                 # the backbone family (reports and the snapshot checks name it)
builder: vista_exp.models.backbones.build_prismatic   # the function that builds it: (model config, tokenizer) -> (model, BackboneSpec)
path: null                      # a snapshot folder in OpenVLA's released layout; null = random weights from the sizes below
dtype: float32                  # weight dtype when loading a snapshot (auto = bfloat16 with CUDA, float32 without)
image_size: 32                  # input side in pixels; a multiple of both towers' patch size
gradient_checkpointing: false   # recompute each block's activations in the backward (less memory, ~1/3 more compute)
attn_implementation: sdpa       # the LM's attention kernel
vocab_size: null                # word vocabulary size when path is null; null = smallest multiple of 64 holding the words and bins
vision:                         # the two towers (timm semantics, see vista_exp/models/vit.py)
  featurizer:                   # DINOv2-style: a class token, register tokens, LayerScale, positions for patches only
    dim: 32                     # width
    depth: 3                    # blocks (features come from the second-to-last)
    heads: 2                    # attention heads
    mlp: 128                    # MLP width
    patch: 8                    # patch side in pixels
    class_token: true           # a class token in front of the patches
    reg_tokens: 4               # register tokens after the class token
    layer_scale: true           # LayerScale (ls1/ls2.scale_factor) on both residual branches
    no_embed_class: true        # position embeddings for the patches only
    attn_pool: false            # no pooling head
  fused_featurizer:             # SigLIP-style: no prefix tokens, no LayerScale, an (unused) attention-pool head
    dim: 48                     # width
    depth: 3                    # blocks (features come from the second-to-last)
    heads: 2                    # attention heads
    mlp: 96                     # MLP width
    patch: 8                    # patch side in pixels (both towers see the same patch grid)
    class_token: false          # no class token
    reg_tokens: 0               # no register tokens
    layer_scale: false          # no LayerScale
    no_embed_class: false       # positions for every token (there are only patches)
    attn_pool: true             # the attention-pool head the checkpoint stores (never run)
text:                           # the Llama language model (when path is null)
  hidden_size: 64               # width
  intermediate_size: 172        # MLP width
  num_layers: 2                 # depth
  num_heads: 2                  # attention heads
  num_kv_heads: 2               # key/value heads
  max_positions: 512            # longest sequence (image tokens + prompt + actions)
lora: null                      # filled by the model/lora group when chosen; null trains every weight
