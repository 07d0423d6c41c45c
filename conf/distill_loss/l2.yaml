# Mean Euclidean (L2) distance between student and teacher action latents (the paper's "VISTA (L2)").
defaults:                       # composed in order
  - schema/latent_distance@_here_   # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
name: l2                        # distillation loss
