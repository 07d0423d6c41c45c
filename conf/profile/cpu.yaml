# @package _global_
# The embedded default: minutes on a laptop-class CPU.
trainer:                        # Lightning Trainer overrides
  max_steps: 1200               # optimizer steps
  val_check_interval: 400       # validate every this many steps
data:                           # data overrides
  batch_size: 32                # samples per step
  num_workers: 2                # DataLoader worker processes
model:                          # model overrides
  image_size: 64                # input side in pixels
