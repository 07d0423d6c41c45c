# @package _global_
# OpenVLA-8step baseline: Stage 0 SFT alone with chunks of 8 actions (the same artifact VISTA starts from).
run_name: openvla_8step         # how reports name this run
horizon: 8                      # H = 8 actions per chunk
pipeline:                       # pipeline overrides
  stages: [stage0]              # Stage 0 only
