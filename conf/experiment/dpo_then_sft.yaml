# @package _global_
# DPO-then-SFT ablation: VISTA without the distillation term (gamma = 0; no teacher pass).
defaults:                       # groups this experiment selects
  - /head@stage0.head: discrete # as in VISTA: Stages 0 and 1 discrete, head= picks the Stage 2 student's
run_name: dpo_then_sft          # how reports name this run
pipeline:                       # pipeline overrides
  stages: [stage0, stage1, stage2]   # all three stages
stage2:                         # Stage 2 overrides
  gamma: 0.0                    # L = L_SFT
