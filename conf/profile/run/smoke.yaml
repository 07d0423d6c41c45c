# @package _global_
# profile=smoke for vista-run: its three stages and its evaluation (the shared settings: conf/profile/smoke.yaml).
stage0:                         # vista-run's Stage 0
  max_steps: 6                  # optimizer steps
  checkpoint_every: 20          # optimizer steps between mid-stage checkpoints
stage1:                         # vista-run's Stage 1
  max_steps: 4                  # optimizer steps
  batch_size: 4                 # samples per step (even: in-batch pairs)
  checkpoint_every: 20          # optimizer steps between mid-stage checkpoints
stage2:                         # vista-run's Stage 2
  max_steps: 4                  # optimizer steps
  checkpoint_every: 20          # optimizer steps between mid-stage checkpoints
eval:                           # evaluation overrides
  episodes_per_task: 1          # one rollout per task
  max_steps: 16                 # steps per rollout
  video: false                  # no videos
