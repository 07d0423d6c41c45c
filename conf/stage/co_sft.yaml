# Co-SFT baseline: one SFT stage on the union of instruction and track-following samples, on a longer schedule.
defaults:                       # starts from the Stage 0 settings
  - sft                         # its module (SFTModule), lr, schedule, batch and step keys
  - _self_                      # then the overrides below
name: co_sft                    # stage name
steps_scale: 1.6667             # train this many times the Stage 0 steps (the paper: 100K against 60K)
needs_tracks: true              # half of its samples are track-following ones
datamodule:                     # instruction and track-following samples of the same split, mixed
  _target_: vista_exp.data.datamodule.CoSFTDataModule   # the mixed samples
