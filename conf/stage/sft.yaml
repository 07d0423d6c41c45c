# Stage 0: instruction-following SFT (OpenVLA-style, chunks of H actions).
name: sft                       # stage type
parent: null                    # policy folder to start from; null = a fresh backbone (Stage 0)
head: null                      # the head this stage trains: discrete, oft, or null = the run's head group
lr: 5e-4                        # Adam learning rate, constant (the paper: 5e-4)
weight_decay: 0.0               # Adam weight decay
schedule: constant              # constant (the paper) | cosine (linear warm-up, then cosine decay to min_lr_ratio * lr)
warmup_steps: 0                 # cosine only: steps of linear warm-up
min_lr_ratio: 0.1               # cosine only: final learning rate as a fraction of lr
max_steps: null                 # optimizer steps; null = trainer.max_steps
epochs: null                    # passes over the stage's training samples instead (the paper's CALVIN Stages 1-2); steps = ceil(epochs x samples / global batch)
batch_size: null                # samples per step per device; null = data.batch_size
checkpoint_every: 1000          # optimizer steps between mid-stage checkpoints (a killed stage resumes from the last); null = only on SIGTERM
val_decode: true                # also decode greedily on validation and log the action L1 error
