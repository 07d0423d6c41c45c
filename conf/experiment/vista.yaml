# @package _global_
# VISTA: Stage 0 SFT -> Stage 1 track-following DPO -> Stage 2 SFT with latent distillation (gamma 0.1, cosine).
defaults:                       # groups this experiment selects
  - /head@stage0.head: discrete # Stages 0 and 1 stay discrete; head=oft makes only the Stage 2 student continuous (VISTA-OFT)
run_name: vista                 # how reports name this run
pipeline:                       # pipeline overrides
  stages: [stage0, stage1, stage2]   # all three stages
