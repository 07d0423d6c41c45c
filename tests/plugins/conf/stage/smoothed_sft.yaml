# A stage from outside the framework (tests/plugins/toy_plugins/stage.py): label-smoothed SFT after Stage 0.
defaults:                       # composed in order
  - common/base@_here_          # the keys every stage has (the framework's conf/stage/common/base.yaml)
  - /model/lora@lora: all_linear   # the adapter it trains on the parent's weights
  - _self_                      # then this file
name: smoothed_sft              # stage name
lr: 5e-4                        # Adam learning rate
smoothing: 0.1                  # label smoothing of the action-token targets
needs_parent: true              # fine-tunes the previous stage's policy
module:                         # the LightningModule, built as _target_(vla, **the other keys)
  _target_: toy_plugins.stage.SmoothedSFTModule   # from PYTHONPATH
  lr: ${..lr}                   # the stage's keys, passed on
  smoothing: ${..smoothing}     # (as above)
  weight_decay: ${..weight_decay}   # (as above)
  schedule: ${..schedule}       # (as above)
  warmup_steps: ${..warmup_steps}   # (as above)
  min_lr_ratio: ${..min_lr_ratio}   # (as above)
