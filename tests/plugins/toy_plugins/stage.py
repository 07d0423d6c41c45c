"""A stage the framework does not ship: SFT with label smoothing on the action tokens, as a fine-tuning stage
after Stage 0 (a new LoRA adapter on the parent's weights, like Stages 1 and 2)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vista_exp.stages.base import StageModule


class SmoothedSFTModule(StageModule):
    """Cross-entropy on the M action tokens and the stop token against targets smoothed by `smoothing`."""

    heads = ("discrete",)  # smoothing is over the action-token distribution

    def __init__(self, vla, lr: float, smoothing: float = 0.1, weight_decay: float = 0.0, **schedule):
        super().__init__(vla, lr, weight_decay, **schedule)
        self.smoothing = float(smoothing)

    def smoothed_loss(self, batch: dict) -> torch.Tensor:
        out = self.vla.forward_actions(batch)  # logits [B, M+1, V] at the positions predicting targets [B, M+1]
        return F.cross_entropy(out.logits.flatten(0, 1).float(), out.targets.flatten(), label_smoothing=self.smoothing)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        loss = self.smoothed_loss(batch)
        self.log("train/loss", loss, batch_size=len(batch["input_ids"]))
        return loss

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        self.log("val/loss", self.smoothed_loss(batch), batch_size=len(batch["input_ids"]), sync_dist=True)
