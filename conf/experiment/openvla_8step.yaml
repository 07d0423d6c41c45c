# @package _global_
# OpenVLA-8step baseline: Stage 0 SFT alone with chunks of 8 actions.
defaults:                       # groups composed into this config, in order
  - override /stage: sft        # Stage 0 only
horizon: 8                      # H = 8 actions per chunk
