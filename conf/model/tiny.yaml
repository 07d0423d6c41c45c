# A tiny random Llava (SigLIP tower + Llama LM) built from config: runs the whole pipeline on a CPU.
defaults:                       # this file first, then the optional adapter from model/lora/
  - schema/tiny@_here_          # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_
  - lora: null                  # null = full fine-tuning (random backbone); all_linear = the paper's LoRA (r=32) on every linear layer; lm_only = on the LM

name: tiny                      # the backbone family (reports and the snapshot checks name it)
builder: vista_exp.models.backbones.build_tiny   # the function that builds it: (model config, tokenizer) -> (model, BackboneSpec)
image_size: 64                  # input side in pixels; must be a multiple of vision.patch_size
gradient_checkpointing: false   # recompute each block's activations in the backward (less memory, ~1/3 more compute)
attn_implementation: sdpa       # attention kernel; "eager" is about 8x slower on CPU
pixel_mean: [0.5, 0.5, 0.5]     # per-channel mean in [0, 1] units (SigLIP normalization)
pixel_std: [0.5, 0.5, 0.5]      # per-channel std in [0, 1] units (SigLIP normalization)
vocab_size: null                # vocabulary size; null = smallest multiple of 64 holding the words and the action bins
vision:                         # the SigLIP vision tower
  hidden_size: 192              # width of the vision transformer
  intermediate_size: 768        # MLP width of the vision transformer
  num_layers: 4                 # vision transformer depth
  num_heads: 3                  # vision attention heads
  patch_size: 16                # patch side in pixels; (image_size / patch_size)^2 image tokens
text:                           # the Llama language model
  hidden_size: 256              # width of the language model
  intermediate_size: 688        # MLP width of the language model
  num_layers: 4                 # language model depth
  num_heads: 4                  # attention heads
  num_kv_heads: 4               # key/value heads (grouped-query attention when < num_heads)
  max_positions: 512            # longest sequence (image tokens + prompt + actions)
lora: null                      # filled by the model/lora group when chosen; null trains every weight
