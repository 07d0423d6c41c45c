# @package _global_
# profile=paper for vista-run: its three stages and its evaluation (the shared settings: conf/profile/paper.yaml).
stage0:                         # Stage 0: Adam 5e-4 constant, global batch 128, 60K steps (80K LIBERO-Long)
  lr: 5e-4                      # Adam learning rate
  schedule: constant            # the paper's schedule
  max_steps: ${oc.select:paper_steps.stage0.${data.name},60000}   # the suite's Stage 0 steps
stage1:                         # Stage 1: Adam 1e-5 constant, global batch 16 (4 GPUs), 60K steps
  lr: 1e-5                      # Adam learning rate
  schedule: constant            # the paper's schedule
  max_steps: 60000              # optimizer steps, every LIBERO suite
  epochs: ${oc.select:paper_epochs.stage1.${data.name},null}   # CALVIN: 5 epochs (replaces max_steps)
  batch_size: ${oc.select:paper_batches.stage1.${data.name},16}   # global batch: 16 (CALVIN: 48)
stage2:                         # Stage 2: Adam 5e-4 constant, global batch 96, 20K / 30K steps
  lr: 5e-4                      # Adam learning rate
  schedule: constant            # the paper's schedule
  max_steps: ${oc.select:paper_steps.stage2.${data.name},20000}   # the suite's Stage 2 steps
  epochs: ${oc.select:paper_epochs.stage2.${data.name}_${head.name},null}   # CALVIN: 12 epochs, 6 with the OFT head (replaces max_steps)
  batch_size: ${oc.select:paper_batches.stage2.${data.name}_${head.name},96}   # global batch: 96 (VISTA-OFT on CALVIN: 64)
eval:                           # evaluation overrides
  episodes_per_task: 50         # the LIBERO protocol: 50 trials per task
