# @package _global_
# The appendix's LIBERO training configurations (Table "VISTA Training Configurations"). Every batch is the global
# batch of the paper's A100s; any devices x nodes split it (per-device batch = global / world, data.max_per_device_batch
# caps it and the rest is accumulated). Suites other than LIBERO take the LIBERO-Spatial schedule.
paper_steps:                    # optimizer steps per suite (data.name), from the appendix
  stage0: {libero_spatial: 60000, libero_object: 60000, libero_goal: 60000, libero_10: 80000}   # Stage 0: 80K for LIBERO-Long
  stage2: {libero_spatial: 20000, libero_object: 30000, libero_goal: 20000, libero_10: 30000}   # Stage 2: 20K Spatial, Goal; 30K Object, Long
trainer:                        # Lightning Trainer overrides
  max_steps: ${oc.select:paper_steps.stage0.${data.name},60000}   # Stage 0 steps for the suite
  val_check_interval: 5000      # validate every this many steps (only when data.val_fraction > 0)
data:                           # data overrides
  batch_size: 128               # Stage 0 global batch (the paper: 128, on 8 GPUs)
  render_size: 256              # OpenVLA's LIBERO data is re-rendered at 256 px
  val_fraction: 0.0             # every demonstration trains, as in the paper (e.g. data.val_fraction=0.05 for a validation split)
  num_workers: 8                # DataLoader worker processes
model:                          # model overrides
  image_size: 224               # model input side in pixels (OpenVLA: 224)
stage0:                         # Stage 0: Adam 5e-4 constant, global batch 128, 60K steps (80K LIBERO-Long)
  lr: 5e-4                      # Adam learning rate
  schedule: constant            # the paper's schedule
  max_steps: ${oc.select:paper_steps.stage0.${data.name},60000}   # the suite's Stage 0 steps
stage1:                         # Stage 1: Adam 1e-5 constant, global batch 16 (4 GPUs), 60K steps
  lr: 1e-5                      # Adam learning rate
  schedule: constant            # the paper's schedule
  max_steps: 60000              # optimizer steps, every suite
  batch_size: 16                # global batch
stage2:                         # Stage 2: Adam 5e-4 constant, global batch 96, 20K / 30K steps
  lr: 5e-4                      # Adam learning rate
  schedule: constant            # the paper's schedule
  max_steps: ${oc.select:paper_steps.stage2.${data.name},20000}   # the suite's Stage 2 steps
  batch_size: 96                # global batch
eval:                           # evaluation overrides
  episodes_per_task: 50         # the LIBERO protocol: 50 trials per task
