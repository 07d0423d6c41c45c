"""Lightning strategies from `trainer.strategy`: auto, ddp, ddp_spawn or fsdp.

fsdp is torch's per-parameter FSDP (`fully_shard`, FSDP2) through Lightning's ModelParallelStrategy, on GPUs
and, over gloo, on the CPU (Lightning's FSDPStrategy wraps torch's older FSDP, which refuses a CPU device).
Each Llama decoder layer and each vision-tower block is one unit, sharded over the devices and gathered for
its forward and backward only; every other module that owns weights (embeddings, tower stems, norms,
projector, heads, adapter matrices) is a unit of its own, since the VLA calls those modules one by one. FSDP2
shards every tensor on its own, so frozen base weights and a trainable adapter may share a unit: only the
trainable ones get gradients and optimizer state. Activation checkpointing is the model's own
(model.gradient_checkpointing, non-reentrant), which FSDP2 composes with.

Checkpoints are gathered on rank 0 and hold what trains only (the adapter under LoRA, every weight otherwise),
as every other strategy's do; they are read back with torch.load(weights_only=True).
"""

from __future__ import annotations

from lightning.pytorch.strategies import ModelParallelStrategy
from omegaconf import DictConfig
from torch import nn

from vista_exp.errors import VistaError

STRATEGIES = ("auto", "ddp", "ddp_spawn", "fsdp")


def block_classes(model: nn.Module) -> set[type[nn.Module]]:
    """The transformer blocks of the model's LM and vision towers (the FSDP units)."""
    from transformers.models.llama.modeling_llama import LlamaDecoderLayer
    from transformers.models.siglip.modeling_siglip import SiglipEncoderLayer

    from vista_exp.models.vit import Block

    known = (LlamaDecoderLayer, SiglipEncoderLayer, Block)
    return {type(m) for m in model.modules() if isinstance(m, known)}


def build_strategy(trainer: DictConfig):
    """What L.Trainer(strategy=...) gets. ddp refuses trainable parameters without a gradient
    (find_unused_parameters=False): none may exist, and the test suite checks every stage for it."""
    name = str(trainer.get("strategy") or "auto")
    if name not in STRATEGIES:
        raise VistaError(f"trainer.strategy={name!r} is not a strategy vista-exp sets up", f"use one of: {', '.join(STRATEGIES)}")
    if name != "fsdp":
        return name
    options = trainer.get("fsdp") or {}  # schema.FSDPOptions has checked its values
    return ShardedStrategy(str(options.get("sharding_strategy", "FULL_SHARD")), bool(options.get("cpu_offload", False)))


class ShardedStrategy(ModelParallelStrategy):
    """FSDP2 over every device as one data-parallel dimension (no tensor parallelism).

    sharding: FULL_SHARD (gathered for each use), SHARD_GRAD_OP (kept gathered from the forward to the
    backward: faster, more memory) or HYBRID_SHARD (sharded within a node, replicated across nodes).
    cpu_offload: sharded parameters, gradients and optimizer state on the CPU between uses."""

    def __init__(self, sharding: str = "FULL_SHARD", cpu_offload: bool = False):
        super().__init__(data_parallel_size="auto", tensor_parallel_size=1, save_distributed_checkpoint=False)
        self.sharding, self.cpu_offload = sharding, cpu_offload

    def setup_environment(self) -> None:
        # every process is a data-parallel rank ("auto" would make it one per node)
        self._data_parallel_size = self.num_nodes * self.num_processes
        super().setup_environment()

    def shard(self, model: nn.Module) -> None:
        """Apply fully_shard to each block, then to each module owning weights outside the blocks, inner ones first
        (LightningModule.configure_model calls this)."""
        from torch.distributed.device_mesh import init_device_mesh
        from torch.distributed.fsdp import CPUOffloadPolicy, FSDPModule, OffloadPolicy, fully_shard

        if isinstance(model, FSDPModule):
            return  # a second fit or validate on the same module
        mesh = self.device_mesh["data_parallel"]
        if self.sharding == "HYBRID_SHARD":
            mesh = init_device_mesh(self.root_device.type, (self.num_nodes, self.num_processes), mesh_dim_names=("replicate", "shard"))
        options = {
            "mesh": mesh,
            "reshard_after_forward": self.sharding != "SHARD_GRAD_OP",
            "offload_policy": CPUOffloadPolicy() if self.cpu_offload else OffloadPolicy(),
        }
        if any(True for _ in model.parameters(recurse=False)):
            names = [n for n, _ in model.named_parameters(recurse=False)]
            raise VistaError(
                f"trainer.strategy=fsdp cannot shard {names}: they belong to the model itself, which is never called as a module",
                "use head.placeholder=zero (the OFT head's default), or trainer.strategy=ddp",
            )
        blocks = tuple(block_classes(model))
        whole = (*blocks, nn.MultiheadAttention)  # units never split: MultiheadAttention reads its out_proj's weights itself
        inside = {id(m) for unit in model.modules() if isinstance(unit, whole) for m in unit.modules() if m is not unit}
        # the rest of the weights in units of the modules that own them: each is called as a module (the VLA calls
        # its backbone piecewise: the vision tower, projector, embeddings, LM and LM head separately)
        owners = [
            m
            for m in model.modules()
            if id(m) not in inside
            and not (blocks and isinstance(m, blocks))
            and (isinstance(m, nn.MultiheadAttention) or any(True for _ in m.parameters(recurse=False)))
        ]
        for unit in [m for m in model.modules() if blocks and isinstance(m, blocks)] + owners[::-1]:  # inner units first
            fully_shard(unit, **options)

    def lightning_module_state_dict(self) -> dict:
        """The trained tensors' full values on rank 0, named as StageModule.state_dict names them (the frozen
        base is not checkpointed, as under every other strategy)."""
        return {f"vla.{name}": t for name, t in full_trained_state(self.lightning_module.vla).items()}


def full_trained_state(model: nn.Module) -> dict:
    """The full value of each trainable parameter of a sharded `model`, by name, on rank 0 and on the CPU (every
    rank must call this: the shards are gathered one unit at a time; the other ranks get an empty dict)."""
    from torch.distributed.checkpoint.state_dict import StateDictOptions, get_model_state_dict

    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    options = StateDictOptions(full_state_dict=True, cpu_offload=True, ignore_frozen_params=True)
    return {k: v for k, v in get_model_state_dict(model, options=options).items() if k in trainable}


def gathered_trained_state(strategy, model: nn.Module) -> dict | None:
    """Under fsdp: full_trained_state(model). Under every other strategy: None (the model holds its weights)."""
    return full_trained_state(model) if isinstance(strategy, ShardedStrategy) else None
