# Lightning Trainer on one GPU.
defaults:                       # composed in order
  - schema/lightning@_here_     # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
accelerator: gpu                # device type
devices: 1                      # devices per node (an int, a list of ids, or auto = all visible)
num_nodes: 1                    # nodes; the world size is devices x num_nodes
strategy: auto                  # auto (one device) | ddp | ddp_spawn | fsdp (see trainer=ddp, trainer=fsdp)
precision: bf16-mixed           # numeric precision
max_steps: 60000                # optimizer steps (the paper: 60K for Stage 0 on LIBERO)
val_check_interval: 2000        # validate every this many training steps
limit_val_batches: 16           # validation batches per check (int) or fraction (float)
num_sanity_val_steps: 2         # validation batches run before the first step (Lightning's check that validation works; 0 = none)
log_every_n_steps: 50           # how often metrics are logged
gradient_clip_val: 1.0          # clip the gradient norm to this (null = off)
progress_bar: rich              # rich = Lightning's rich progress bar; none = no bar
enable_checkpointing: true      # Lightning checkpoints for resuming (the policy is always saved at the end)
profiler: null                  # simple = seconds per fit hook (forward, backward, optimizer, data, validation, callbacks), advanced = cProfile per hook; report in the stage folder's fit-profile.txt
