# @package _global_
# Co-SFT ablation: one SFT stage on instruction + track-following samples, 5/3 of Stage 0's steps (the paper: 100K vs 60K).
defaults:                       # groups this experiment selects
  - override /stage@stage0: co_sft   # the mixed-data SFT stage
run_name: co_sft                # how reports name this run
pipeline:                       # pipeline overrides
  stages: [stage0]              # the single stage
