# Negative mean cosine similarity between student and teacher action latents (the paper's default).
defaults:                       # composed in order
  - schema/latent_distance@_here_   # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: cosine                    # distillation loss
