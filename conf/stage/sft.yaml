# Stage 0: instruction-following SFT (OpenVLA-style, chunks of H actions).
name: sft                       # stage type
lr: 5e-4                        # Adam learning rate, constant (the paper: 5e-4)
weight_decay: 0.0               # Adam weight decay
val_decode: true                # also decode greedily on validation and log the action L1 error
