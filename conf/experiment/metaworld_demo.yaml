# @package _global_
# The embedded default (`make demo`): Stage 0 on scripted Meta-World demonstrations, on a CPU in minutes.
defaults:                       # groups this experiment selects
  - override /data: metaworld_mt10   # Meta-World MT10 demonstrations
data:                           # data overrides
  tasks: [reach-v3, drawer-close-v3, button-press-topdown-v3, window-open-v3]   # four MT10 tasks
  render_size: 64               # rendered image side in pixels (small: CPU)
stage:                          # stage overrides
  lr: 1e-3                      # Adam, constant; a random tiny backbone learns faster than the paper's 5e-4 for LoRA
