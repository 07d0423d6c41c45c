# OpenVLA-7B's exact shapes (DINOv2 ViT-L/14 with registers + SigLIP so400m/14, fused GELU projector, Llama-2 7B)
# with random weights: throughput and memory checks without the checkpoint (benchmarks/gpu_check.py). For training,
# model=openvla_7b loads the released weights.
defaults:                       # this file first, then the optional adapter from model/lora/
  - schema/prismatic@_here_     # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_
  - lora: all_linear            # OpenVLA's LoRA: r = 32, alpha = 16, every linear layer of the VLA

name: prismatic                 # the backbone family (reports and the snapshot checks name it)
builder: vista_exp.models.backbones.build_prismatic   # the function that builds it: (model config, tokenizer) -> (model, BackboneSpec)
path: null                      # random weights from the sizes below (never a snapshot: that is model=openvla_7b)
dtype: auto                     # weight dtype: auto = bfloat16 with CUDA (as OpenVLA trains), float32 on a CPU
image_size: 224                 # both towers take 224 px: 16 x 16 patches of 14 px
gradient_checkpointing: false   # recompute each block's activations in the backward (less memory, ~1/3 more compute)
attn_implementation: sdpa       # the LM's attention kernel
vocab_size: 32064               # the checkpoint's embedding rows (Llama-2's 32000 + pad, padded to a multiple of 64)
vision:                         # the two towers (timm semantics, see vista_exp/models/vit.py; TIMM_TOWERS there)
  featurizer:                   # vit_large_patch14_reg4_dinov2.lvd142m
    dim: 1024                   # width
    depth: 24                   # blocks (features come from the second-to-last)
    heads: 16                   # attention heads
    mlp: 4096                   # MLP width
    patch: 14                   # patch side in pixels
    class_token: true           # a class token in front of the patches
    reg_tokens: 4               # register tokens after the class token
    layer_scale: true           # LayerScale on both residual branches
    no_embed_class: true        # position embeddings for the patches only
    attn_pool: false            # no pooling head
  fused_featurizer:             # vit_so400m_patch14_siglip_224
    dim: 1152                   # width
    depth: 27                   # blocks (features come from the second-to-last)
    heads: 16                   # attention heads
    mlp: 4304                   # MLP width
    patch: 14                   # patch side in pixels
    class_token: false          # no class token
    reg_tokens: 0               # no register tokens
    layer_scale: false          # no LayerScale
    no_embed_class: false       # positions for every token
    attn_pool: true             # the attention-pool head the checkpoint stores (never run)
text:                           # Llama-2 7B
  hidden_size: 4096             # width
  intermediate_size: 11008      # MLP width
  num_layers: 32                # depth
  num_heads: 32                 # attention heads
  num_kv_heads: 32              # key/value heads
  max_positions: 2048           # longest sequence
lora: null                      # filled by the model/lora group when chosen; null trains every weight
