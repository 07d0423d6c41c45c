# Lightning Trainer on one GPU.
accelerator: gpu                # device type
devices: 1                      # number of devices
precision: bf16-mixed           # numeric precision
max_steps: 60000                # optimizer steps (the paper: 60K for Stage 0 on LIBERO)
val_check_interval: 2000        # validate every this many training steps
limit_val_batches: 16           # validation batches per check (int) or fraction (float)
log_every_n_steps: 50           # how often metrics are logged
gradient_clip_val: 1.0          # clip the gradient norm to this (null = off)
progress_bar: rich              # rich = Lightning's rich progress bar; none = no bar
enable_checkpointing: true      # Lightning checkpoints for resuming (the policy is always saved at the end)
