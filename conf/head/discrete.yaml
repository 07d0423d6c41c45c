# OpenVLA's discrete head: actions as the last n_bins tokens of the vocabulary, decoded autoregressively.
defaults:                       # composed in order
  - schema/discrete@_here_      # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
_target_: vista_exp.models.heads.DiscreteHead  # the ActionHead class (models/heads.py)
name: discrete                  # the head's name in reports and in stages' `heads`
n_bins: 256                     # action bins over [-1, 1] (OpenVLA: 256)
decode_support: full            # full = argmax over the whole vocabulary (OpenVLA); action_bins = only the bin ids
temperature: 0.0                # 0 = greedy decoding; > 0 samples with this temperature
