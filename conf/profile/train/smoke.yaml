# @package _global_
# profile=smoke for vista-train: its stage (the shared settings: conf/profile/smoke.yaml).
stage:                          # vista-train's stage
  checkpoint_every: 20          # optimizer steps between mid-stage checkpoints
