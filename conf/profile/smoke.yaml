# @package _global_
# CI-sized: a few steps on a few frames, seconds on 2 cores.
trainer:                        # Lightning Trainer overrides
  max_steps: 6                  # optimizer steps
  val_check_interval: 3         # validate every this many steps
  limit_val_batches: 1          # validation batches per check
  num_sanity_val_steps: 0       # no check before the first step: the validation at step 3 runs the same code
  log_every_n_steps: 1          # log every step
data:                           # data overrides
  batch_size: 4                 # samples per step
  val_batch_size: 4             # samples per validation step
  num_workers: 0                # load in the main process (fast start)
model:                          # model overrides
  image_size: 32                # input side in pixels
threads: ${oc.env:VISTA_THREADS,2}  # torch CPU threads; VISTA_THREADS in the environment wins (the test suite's parallel workers take 1 each)
vc:                             # visual conditioning overrides
  frames: 2                     # fixed frames measured
