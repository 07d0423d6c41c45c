# Stage 2: instruction-following SFT with latent distillation from the frozen Stage 1 teacher.
defaults:                       # starts from the Stage 0 settings
  - sft                         # lr, schedule, batch and step keys
  - /model/lora@lora: all_linear   # the student's new adapter on the merged Stage 1 weights (lm_only: the LM alone)
  - _self_                      # then the overrides below
name: distill                   # stage type
lr: 5e-4                        # Adam learning rate, constant (the paper: 5e-4)
gamma: 0.1                      # weight of the distillation loss (the paper: 0.1; 0 = DPO-then-SFT)
val_decode: false               # (unused by this stage)
