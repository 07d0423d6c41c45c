# OpenVLA-OFT's continuous head: parallel decoding of the H*D action latents, an MLP, L1 on normalized actions.
defaults:                       # composed in order
  - schema/oft@_here_           # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
_target_: vista_exp.models.heads.OFTHead  # the ActionHead class (models/heads.py)
name: oft                       # the head's name in reports and in stages' `heads`
n_bins: 256                     # action bins kept in the vocabulary (the discrete teacher of Stage 2 uses them)
placeholder: zero               # action-position input embeddings: zero (OpenVLA-OFT's default) or learned (one shared vector)
mlp: residual                   # residual = OpenVLA-OFT's L1 head (LN, Linear, ReLU, 2 residual blocks, LN, Linear); mlp4 = the paper's "4-layer MLP"
hidden: null                    # MLP width; null = the LM's hidden size
attention: openvla_oft          # openvla_oft = OpenVLA-OFT's code: all positions bidirectional over [prefix, placeholders, stop], latents at the position before each placeholder; causal_prefix = causal prompt, bidirectional action block, latents at the placeholders
