# Stage 0: instruction-following SFT (OpenVLA-style, chunks of H actions).
defaults:                       # composed in order
  - schema/sft@_here_           # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - common/base@_here_          # the keys every stage has (conf/stage/common/base.yaml)
  - _self_                      # then this file
name: sft                       # stage name (run records, logs and checkpoints name the stage by it)
val_decode: true                # also decode greedily on validation and log the action L1 error
module:                         # the LightningModule this stage trains, built as _target_(vla, **the other keys)
  _target_: vista_exp.stages.SFTModule   # next-token cross-entropy on the action tokens (or the OFT head's L1)
  lr: ${..lr}                   # the stage's keys, passed on
  weight_decay: ${..weight_decay}   # (as above)
  val_decode: ${..val_decode}   # (as above)
  schedule: ${..schedule}       # (as above)
  warmup_steps: ${..warmup_steps}   # (as above)
  min_lr_ratio: ${..min_lr_ratio}   # (as above)
