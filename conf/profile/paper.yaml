# @package _global_
# The appendix's LIBERO settings (global batches of 8 A100s; per-device batch = global / devices).
trainer:                        # Lightning Trainer overrides
  max_steps: 60000              # Stage 0 steps (the paper: 60K; 80K for LIBERO-Long)
  val_check_interval: 5000      # validate every this many steps
data:                           # data overrides
  batch_size: 128               # Stage 0 global batch (the paper: 128)
  num_workers: 8                # DataLoader worker processes
model:                          # model overrides
  image_size: 224               # model input side in pixels (OpenVLA: 224)
stage0:                         # Stage 0: Adam 5e-4 constant, batch 128, 60K steps
  lr: 5e-4                      # Adam learning rate
  schedule: constant            # the paper's schedule
stage1:                         # Stage 1: Adam 1e-5 constant, batch 16, 60K steps
  lr: 1e-5                      # Adam learning rate
  max_steps: 60000              # optimizer steps
  batch_size: 16                # global batch
stage2:                         # Stage 2: Adam 5e-4 constant, batch 96, 20K steps (Spatial, Goal; 30K Object, Long)
  lr: 5e-4                      # Adam learning rate
  max_steps: 20000              # optimizer steps
  batch_size: 96                # global batch
eval:                           # evaluation overrides
  episodes_per_task: 50         # the LIBERO protocol: 50 trials per task
