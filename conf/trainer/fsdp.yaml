# Fully sharded data parallel (torch's fully_shard through Lightning's ModelParallelStrategy): weights, gradients and
# optimizer state sharded over the devices. Units (vista_exp/strategies.py): one per Llama decoder layer and vision
# block, one per other module that owns weights. On the CPU (gloo): trainer.accelerator=cpu trainer.precision=32-true.
defaults:                       # the one-GPU settings, then the overrides below
  - gpu
  - _self_
devices: auto                   # devices per node (auto = every visible GPU)
num_nodes: 1                    # nodes
strategy: fsdp                  # vista_exp.strategies.build_strategy builds the ShardedStrategy from the keys below
fsdp:                           # FSDP options
  sharding_strategy: FULL_SHARD   # FULL_SHARD | SHARD_GRAD_OP | HYBRID_SHARD (shard within a node, replicate across)
  cpu_offload: false            # keep sharded parameters on the CPU between uses (slower; for memory-bound cases)
