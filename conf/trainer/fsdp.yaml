# Fully sharded data parallel (Lightning's FSDPStrategy): weights, gradients and optimizer state sharded over the
# devices. Wrap policy (vista_exp/strategies.py): one unit per Llama decoder layer and vision block, and under LoRA
# one per trainable leaf (adapter matrices, OFT head), so no unit mixes frozen and trainable tensors.
# model.gradient_checkpointing=true checkpoints the same blocks through the strategy.
defaults:                       # the one-GPU settings, then the overrides below
  - gpu
  - _self_
devices: auto                   # devices per node (auto = every visible GPU)
num_nodes: 1                    # nodes
strategy: fsdp                  # vista_exp.strategies.build_strategy builds the FSDPStrategy from the keys below
fsdp:                           # FSDP options
  sharding_strategy: FULL_SHARD   # FULL_SHARD | SHARD_GRAD_OP | HYBRID_SHARD (shard within a node, replicate across)
  cpu_offload: false            # keep sharded parameters on the CPU between uses (slower; for memory-bound cases)
