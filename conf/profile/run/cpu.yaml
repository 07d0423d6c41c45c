# @package _global_
# profile=cpu for vista-run: its three stages and its evaluation (the shared settings: conf/profile/cpu.yaml).
stage0:                         # vista-run's Stage 0 (a random tiny backbone trained from scratch)
  max_steps: null               # trainer.max_steps above
  lr: 1e-3                      # from scratch takes a higher rate than the paper's LoRA 5e-4
  schedule: cosine              # warm-up then decay: the from-scratch model needs it to settle
  warmup_steps: 100             # linear warm-up steps
  checkpoint_every: 200         # optimizer steps between mid-stage checkpoints (a killed stage loses at most these)
stage1:                         # vista-run's Stage 1 (track-following DPO)
  max_steps: 300                # optimizer steps
  batch_size: 16                # samples per step (the paper's Stage 1 batch: 16)
  lr: 1e-4                      # the paper's 1e-5 moves a tiny model's adapter too little in 300 steps
  checkpoint_every: 100         # optimizer steps between mid-stage checkpoints
stage2:                         # vista-run's Stage 2 (distillation)
  max_steps: 600                # optimizer steps
  checkpoint_every: 200         # optimizer steps between mid-stage checkpoints
