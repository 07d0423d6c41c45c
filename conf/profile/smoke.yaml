# @package _global_
# CI-sized: a few steps on a few frames, seconds on 2 cores.
trainer:                        # Lightning Trainer overrides
  max_steps: 6                  # optimizer steps
  val_check_interval: 3         # validate every this many steps
  limit_val_batches: 1          # validation batches per check
  log_every_n_steps: 1          # log every step
data:                           # data overrides
  batch_size: 4                 # samples per step
  val_batch_size: 4             # samples per validation step
  num_workers: 0                # load in the main process (fast start)
model:                          # model overrides
  image_size: 32                # input side in pixels
threads: 2                      # torch CPU threads
