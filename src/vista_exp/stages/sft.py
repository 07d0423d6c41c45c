"""Stage 0: OpenVLA-style SFT, cross-entropy on the H*D action tokens and the stop token (discrete head),
or OpenVLA-OFT's L1 regression on normalized actions (`head=oft`)."""

from __future__ import annotations

import torch
from torchmetrics import MeanAbsoluteError, MeanMetric

from vista_exp.models.vla import VLA
from vista_exp.stages.base import StageModule


def prompt_part(batch: dict, n_targets: int) -> dict:
    """Drop the trailing targets of a left-padded training batch, leaving what `predict` takes."""
    return {
        "input_ids": batch["input_ids"][:, :-n_targets],
        "attention_mask": batch["attention_mask"][:, :-n_targets],
        "pixel_values": batch["pixel_values"],
    }


class SFTModule(StageModule):
    """Logs loss and teacher-forced action-token accuracy; on validation also the L1 error of greedily
    decoded actions (normalized units), which is what the policy will actually output."""

    def __init__(self, vla: VLA, lr: float, weight_decay: float = 0.0, val_decode: bool = True, **schedule):
        super().__init__(vla, lr, weight_decay, **schedule)
        self.val_decode = val_decode
        self.train_acc, self.val_acc = MeanMetric(), MeanMetric()
        self.val_l1 = MeanAbsoluteError()

    def _step(self, batch: dict):
        """(loss, teacher-forced action-token accuracy; None for a head without action tokens, e.g. OFT)."""
        if not self.vla.head.tokens:
            return self.vla.loss(batch), None
        out = self.vla.forward_actions(batch)
        loss = self.vla.sft_loss(out)
        m = self.vla.n_action_tokens
        correct = (out.logits[:, :m].argmax(-1) == out.targets[:, :m]).float().mean()
        return loss, correct

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        loss, acc = self._step(batch)
        self.log("train/loss", loss, prog_bar=True, batch_size=len(batch["input_ids"]))
        if acc is not None:
            self.train_acc(acc)
            self.log("train/action_token_acc", self.train_acc, batch_size=len(batch["input_ids"]))
        return loss

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        loss, acc = self._step(batch)
        b = len(batch["input_ids"])
        self.log("val/loss", loss, prog_bar=True, batch_size=b, sync_dist=True)  # over every rank's share
        if acc is not None:
            self.val_acc(acc)
            self.log("val/action_token_acc", self.val_acc, batch_size=b)
        if self.val_decode:
            self.val_l1(self.vla.predict_normalized(prompt_part(batch, self.vla.n_action_tokens + 1)), batch["actions"])
            self.log("val/action_l1", self.val_l1, prog_bar=True, batch_size=b)
