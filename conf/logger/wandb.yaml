# Weights & Biases (offline by default: `wandb sync <dir>` uploads later) and a CSV copy.
wandb:
  enabled: true                 # log to wandb
  project: vista-exp            # wandb project name
  mode: offline                 # offline | online | disabled
csv:
  enabled: true                 # also write metrics.csv into the job folder
