# @package _global_
# Stage 0 alone through vista-train on four Meta-World tasks (the quick check; `make demo` runs the pipeline).
defaults:                       # groups this experiment selects
  - override /data: metaworld_mt10   # Meta-World MT10 demonstrations
data:                           # data selection
  tasks: [reach-v3, drawer-close-v3, button-press-topdown-v3, window-open-v3]   # four MT10 tasks
  render_size: 64               # rendered image side in pixels (small: CPU)
stage:                          # stage overrides
  lr: 1e-3                      # Adam; a random tiny backbone trained from scratch takes a higher rate than the paper's LoRA 5e-4
  schedule: cosine              # warm-up then decay: the from-scratch model needs it to settle (the paper's constant rate is for LoRA)
  warmup_steps: 100             # linear warm-up steps
