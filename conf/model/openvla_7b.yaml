# OpenVLA-7B (the paper's backbone), loaded from a released snapshot folder: no network, no remote code, no timm.
defaults:                       # this file first, then the adapter from model/lora/
  - schema/prismatic@_here_     # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_
  - lora: all_linear            # OpenVLA's LoRA: r = 32, alpha = 16, every linear layer of the VLA

name: prismatic                 # the backbone family (reports and the snapshot checks name it)
builder: vista_exp.models.backbones.build_prismatic   # the function that builds it: (model config, tokenizer) -> (model, BackboneSpec)
path: null                      # required: the local snapshot folder, openvla/openvla-7b or a fine-tuned release (e.g. openvla-7b-finetuned-libero-spatial)
dtype: auto                     # bfloat16 with CUDA (as OpenVLA trains), float32 on a CPU
image_size: 224                 # both towers take 224 px (the checkpoint's image_sizes)
gradient_checkpointing: false   # recompute each block's activations in the backward (less memory, ~1/3 more compute)
attn_implementation: sdpa       # the LM's attention kernel (flash_attention_2 where installed)
vocab_size: null                # unused: the checkpoint's Llama tokenizer decides
lora: null                      # filled by the model/lora group
