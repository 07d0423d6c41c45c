# LoRA as OpenVLA applies it: every linear layer of the whole VLA (vision towers, projector, LM, lm_head).
defaults:                       # composed in order
  - schema/adapter@_here_       # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
r: 32                           # adapter rank (the paper: 32 in every stage)
alpha: 16                       # scaling numerator, min(r, 16) as in OpenVLA (scale = alpha / r)
dropout: 0.0                    # dropout on the adapter input
target_modules: all_linear      # every nn.Linear except the tower parts that never run (vista_exp.models.lora.target_modules)
