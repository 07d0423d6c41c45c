# Stage 2: instruction-following SFT with latent distillation from the frozen Stage 1 teacher.
defaults:                       # composed in order
  - schema/distill@_here_       # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - common/base@_here_          # the keys every stage has (conf/stage/common/base.yaml)
  - /model/lora@lora: all_linear   # the student's new adapter on the merged Stage 1 weights (lm_only: the LM alone)
  - _self_                      # then this file
name: distill                   # stage name
lr: 5e-4                        # Adam learning rate, constant (the paper: 5e-4)
gamma: 0.1                      # weight of the distillation loss (the paper: 0.1; 0 = DPO-then-SFT)
needs_parent: true              # the Stage 1 policy: the student's starting weights and the frozen teacher
needs_tracks: true              # the teacher reads the track view of each frame
datamodule:                     # each frame in both views: plain for the student, overlaid for the teacher
  _target_: vista_exp.data.datamodule.PairedDataModule   # the paired samples
module:                         # the LightningModule this stage trains, built as _target_(vla, **the other keys)
  _target_: vista_exp.stages.DistillModule   # SFT + gamma x the latent distance to the teacher
  lr: ${..lr}                   # the stage's keys, passed on
  gamma: ${..gamma}             # (as above)
  distill: ${distill_loss.name}   # the latent distance: the distill_loss group (cosine or l2)
  weight_decay: ${..weight_decay}   # (as above)
  schedule: ${..schedule}       # (as above)
  warmup_steps: ${..warmup_steps}   # (as above)
  min_lr_ratio: ${..min_lr_ratio}   # (as above)
