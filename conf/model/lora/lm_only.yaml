# LoRA on the language model only (r = 32, alpha = min(r, 16)): the vision tower and projector stay frozen.
defaults:                       # composed in order
  - schema/adapter@_here_       # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
r: 32                           # adapter rank
alpha: 16                       # scaling numerator (scale = alpha / r)
dropout: 0.0                    # dropout on the adapter input
target_modules: '.*language_model.*\.(q_proj|k_proj|v_proj|o_proj|gate_proj|up_proj|down_proj)$'   # regex over module names
