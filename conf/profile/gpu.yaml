# @package _global_
# A single GPU: the paper's Stage 0 batch (128) needs 8 GPUs; this is one GPU's share.
trainer:                        # Lightning Trainer overrides
  max_steps: 60000              # optimizer steps (the paper: 60K for LIBERO Stage 0)
  val_check_interval: 2000      # validate every this many steps
data:                           # data overrides
  batch_size: 16                # samples per step on one GPU
  num_workers: 8                # DataLoader worker processes
model:                          # model overrides
  image_size: 224               # model input side in pixels
