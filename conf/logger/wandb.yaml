# Weights & Biases (offline by default: `wandb sync <dir>` uploads later) and a CSV copy.
defaults:                       # composed in order
  - schema/loggers@_here_       # its keys' types and ranges (vista_exp/schema.py), under this file's values
  - _self_                      # then this file
wandb:                          # Weights & Biases logger
  enabled: true                 # log to wandb
  project: vista-exp            # wandb project name
  mode: offline                 # offline | online | disabled
csv:                            # CSV logger
  enabled: true                 # also write metrics.csv into the job folder
  flush_every_n_steps: 100     # steps between writes of metrics.csv to disk (1 = every logged step, what a killed run keeps)
