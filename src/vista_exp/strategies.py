"""Lightning strategies from `trainer.strategy`: auto, ddp, ddp_spawn or fsdp.

FSDP wrap policy (trainer=fsdp). Each Llama decoder layer and each vision-tower block is one FSDP unit,
and, when the model has frozen weights under an adapter, every leaf module with trainable weights (LoRA's
A and B matrices, the OFT head's layers) is a unit of its own. So no flat parameter mixes frozen and
trainable tensors: with mixed units FSDP either refuses (use_orig_params=False) or keeps a gradient
buffer the size of the whole unit, frozen part included (use_orig_params=True), which for a 7B model under
LoRA is about 13 GiB of gradients that are never used. The cost is many small all-gathers for the
adapter units, which is small next to the decoder layers' own. Activation checkpointing, when on, wraps
the same decoder layers and vision blocks, so each layer's activations are recomputed in the backward.
"""

from __future__ import annotations

import functools

from lightning.pytorch.strategies import FSDPStrategy
from lightning.pytorch.strategies import fsdp as lightning_fsdp
from omegaconf import DictConfig
from torch import nn

from vista_exp.errors import VistaError

STRATEGIES = ("auto", "ddp", "ddp_spawn", "fsdp")


def block_classes(model: nn.Module) -> set[type[nn.Module]]:
    """The transformer blocks of the model's LM and vision towers (the FSDP units and checkpointing units)."""
    from transformers.models.llama.modeling_llama import LlamaDecoderLayer
    from transformers.models.siglip.modeling_siglip import SiglipEncoderLayer

    from vista_exp.models.vit import Block

    known = (LlamaDecoderLayer, SiglipEncoderLayer, Block)
    return {type(m) for m in model.modules() if isinstance(m, known)}


def has_trainable_leaf(module: nn.Module) -> bool:
    """A leaf module whose own weights train (its own FSDP unit when other weights are frozen)."""
    return not list(module.children()) and any(p.requires_grad for p in module.parameters(recurse=False))


def fsdp_policy(model: nn.Module):
    """auto_wrap_policy: blocks, plus trainable leaves when some weights are frozen (see the module docstring)."""
    from torch.distributed.fsdp.wrap import _or_policy, lambda_auto_wrap_policy, transformer_auto_wrap_policy

    blocks = functools.partial(transformer_auto_wrap_policy, transformer_layer_cls=block_classes(model))
    if all(p.requires_grad for p in model.parameters()):
        return blocks
    leaves = functools.partial(lambda_auto_wrap_policy, lambda_fn=has_trainable_leaf)
    return functools.partial(_or_policy, policies=[leaves, blocks])


def build_strategy(trainer: DictConfig, model: nn.Module | None = None, checkpoint_blocks: bool = False):
    """What L.Trainer(strategy=...) gets; checkpoint_blocks: FSDP's activation checkpointing of the blocks
    (model.gradient_checkpointing under FSDP). ddp refuses trainable parameters without a gradient
    (find_unused_parameters=False): none may exist, and the test suite checks every stage for it."""
    name = str(trainer.get("strategy") or "auto")
    if name not in STRATEGIES:
        raise VistaError(f"trainer.strategy={name!r} is not a strategy vista-exp sets up", f"use one of: {', '.join(STRATEGIES)}")
    if name in ("auto", "ddp", "ddp_spawn"):
        return name
    if model is None:
        raise ValueError("the FSDP strategy needs the model to choose its wrap policy")
    options = trainer.get("fsdp") or {}
    checkpointing = block_classes(model) if checkpoint_blocks else None
    return WeightsOnlyFSDPStrategy(
        auto_wrap_policy=fsdp_policy(model),
        activation_checkpointing_policy=checkpointing,
        sharding_strategy=str(options.get("sharding_strategy", "FULL_SHARD")),
        cpu_offload=bool(options.get("cpu_offload", False)),
        use_orig_params=True,
        state_dict_type="full",
    )


class WeightsOnlyFSDPStrategy(FSDPStrategy):
    """Lightning's FSDPStrategy, except that a full-state checkpoint is read by torch.load(weights_only=True).
    Lightning reads one with its own lazy unpickler, which runs pickled code whatever `weights_only` says, so a
    checkpoint replaced after checkpointing.load_checkpoint checked it could still run code there."""

    def load_checkpoint(self, checkpoint_path, weights_only: bool | None = None) -> dict:
        from unittest import mock

        from vista_exp.checkpointing import load_checkpoint

        # the module-level loader Lightning's method calls for a full-state file; the method is otherwise its own
        with mock.patch.object(lightning_fsdp, "_lazy_load", load_checkpoint):
            return super().load_checkpoint(checkpoint_path, weights_only=True)
