"""What every stage shares: the VLA, Adam with a constant learning rate, trainable-only checkpoints."""

from __future__ import annotations

import lightning as L
import torch

from vista_exp.models.vla import VLA


class StageModule(L.LightningModule):
    def __init__(self, vla: VLA, lr: float, weight_decay: float = 0.0):
        super().__init__()
        self.vla = vla
        self.lr, self.weight_decay = float(lr), float(weight_decay)

    def trainable_parameters(self) -> list[torch.nn.Parameter]:
        return [p for p in self.vla.parameters() if p.requires_grad]

    def configure_optimizers(self):
        # the paper trains every stage with Adam at a constant learning rate
        return torch.optim.Adam(self.trainable_parameters(), lr=self.lr, weight_decay=self.weight_decay)

    def state_dict(self, *args, **kwargs):
        # checkpoints hold what trains, not the frozen base weights under an adapter
        full = super().state_dict(*args, **kwargs)
        trainable = {n for n, p in self.named_parameters() if p.requires_grad}
        return {k: v for k, v in full.items() if k in trainable}

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        return super().load_state_dict(state_dict, strict=False, assign=assign)
