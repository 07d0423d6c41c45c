# @package _global_
# The embedded default (`make demo`): Stage 0 on scripted Meta-World demonstrations, on a CPU in minutes.
defaults:                       # groups this experiment selects
  - override /data: metaworld_mt10   # Meta-World MT10 demonstrations
data:                           # data overrides
  tasks: [reach-v3, drawer-close-v3, button-press-topdown-v3, window-open-v3]   # four MT10 tasks
  render_size: 64               # rendered image side in pixels (small: CPU)
  batch_size: 16                # samples per step
model:                          # model overrides
  image_size: 64                # model input side in pixels
stage:                          # stage overrides
  lr: 1e-3                      # Adam, constant; a random tiny backbone learns faster than the paper's 5e-4 for LoRA
trainer:                        # Lightning Trainer overrides
  max_steps: 1500               # optimizer steps
  val_check_interval: 500       # validate every this many steps
