# Co-SFT baseline: one SFT stage on the union of instruction and track-following samples, on a longer schedule.
defaults:                       # starts from the Stage 0 settings
  - sft                         # lr, schedule, batch and step keys of Stage 0
  - _self_                      # then the overrides below
name: co_sft                    # stage type
steps_scale: 1.6667             # train this many times the Stage 0 steps (the paper: 100K against 60K)
