# @package _global_
# VISTA-OFT: discrete Stages 0 and 1 (shared with VISTA), then a continuous OFT student distilled from the discrete teacher.
defaults:                       # groups this experiment selects
  - vista                       # the three stages, Stage 0 discrete
  - override /head: oft         # the Stage 2 student's head
  - _self_                      # then the overrides below
run_name: vista_oft             # how reports name this run
