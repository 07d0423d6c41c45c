# Data-parallel training on every GPU of the node(s): Lightning's DDP, one process per device.
# Batches stay global (data.batch_size, stage*.batch_size): each device takes batch / (devices x num_nodes).
defaults:                       # the one-GPU settings, then the overrides below
  - gpu
  - _self_
devices: auto                   # devices per node (auto = every visible GPU)
num_nodes: 1                    # nodes (under SLURM: hydra.launcher.nodes, with tasks_per_node = devices)
strategy: ddp                   # Lightning re-runs the command for ranks 1..N-1 (in a multirun: ddp_spawn or hydra/launcher=slurm)
