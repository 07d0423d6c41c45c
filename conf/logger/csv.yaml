# CSV only (no wandb).
wandb:
  enabled: false                # log to wandb
  project: vista-exp            # wandb project name
  mode: offline                 # offline | online | disabled
csv:
  enabled: true                 # write metrics.csv into the job folder
