"""What every stage shares: the VLA, Adam with a constant learning rate, trainable-only checkpoints."""

from __future__ import annotations

import contextlib
import math

import lightning as L
import torch

from vista_exp.models.vla import VLA


@contextlib.contextmanager
def previous_stage(vla: VLA):
    """The frozen previous-stage model (Stage 1's reference, Stage 2's teacher): the same weights with the
    current adapter disabled, in eval mode and without gradients, whatever mode Lightning left the module in."""
    backbone = vla.backbone
    if not hasattr(backbone, "disable_adapter"):
        raise TypeError("the previous-stage view needs a LoRA-wrapped backbone (stages after Stage 0 always train one)")
    was_training = backbone.training
    backbone.eval()
    try:
        with backbone.disable_adapter(), torch.no_grad():
            yield vla
    finally:
        backbone.train(was_training)


class StageModule(L.LightningModule):
    """A stage's LightningModule. A stage's YAML names its subclass (module._target_) and passes its keys."""

    # trained forward passes per step, for the memory estimate (models/memory.py: frozen passes keep nothing)
    trained_passes = 1
    # the heads this stage can train; None = any
    heads: tuple[str, ...] | None = None

    def __init__(
        self, vla: VLA, lr: float, weight_decay: float = 0.0, schedule: str = "constant", warmup_steps: int = 0, min_lr_ratio: float = 0.1
    ):
        super().__init__()
        if schedule not in ("constant", "cosine"):
            raise ValueError(f"stage.schedule must be constant or cosine, not {schedule!r}")
        self.vla = vla
        self.lr, self.weight_decay = float(lr), float(weight_decay)
        self.schedule, self.warmup_steps, self.min_lr_ratio = schedule, int(warmup_steps), float(min_lr_ratio)

    def activation_load(self, seq_len: int) -> tuple[int, int]:
        """(LM tokens, image encodings) per sample of seq_len tokens that keep activations for backward (the memory
        estimate, models/memory.py): one trained pass."""
        return seq_len, 1

    def trainable_parameters(self) -> list[torch.nn.Parameter]:
        return [p for p in self.vla.parameters() if p.requires_grad]

    def lr_factor(self, step: int, total: int) -> float:
        """Multiplier of the base learning rate at `step`: 1 (constant) or linear warm-up then cosine decay."""
        if self.schedule == "constant":
            return 1.0
        if step < self.warmup_steps:
            return (step + 1) / self.warmup_steps
        progress = min(1.0, (step - self.warmup_steps) / max(1, total - self.warmup_steps))
        return self.min_lr_ratio + (1 - self.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * progress))

    def configure_optimizers(self):
        # the paper trains every stage with Adam at a constant learning rate (stage.schedule=constant)
        opt = torch.optim.Adam(self.trainable_parameters(), lr=self.lr, weight_decay=self.weight_decay)
        if self.schedule == "constant":
            return opt
        total = max(1, int(self.trainer.max_steps))
        sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda step: self.lr_factor(step, total))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    def configure_model(self) -> None:
        # trainer.strategy=fsdp shards the model here, where Lightning hands it over (strategies.ShardedStrategy)
        shard = getattr(self.trainer.strategy, "shard", None)
        if shard is not None:
            shard(self.vla)

    def state_dict(self, *args, **kwargs):
        # checkpoints hold what trains, not the frozen base weights under an adapter
        full = super().state_dict(*args, **kwargs)
        trainable = {n for n, p in self.named_parameters() if p.requires_grad}
        return {k: v for k, v in full.items() if k in trainable}

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        return super().load_state_dict(state_dict, strict=False, assign=assign)
