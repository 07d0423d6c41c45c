# @package _global_
# OpenVLA-OFT baseline: Stage 0 alone with the continuous parallel-decoding head (L1 regression).
defaults:                       # groups this experiment selects
  - override /head: oft         # the OFT head
run_name: openvla_oft           # how reports name this run
pipeline:                       # pipeline overrides
  stages: [stage0]              # Stage 0 only
