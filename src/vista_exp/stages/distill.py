"""Stage 2: instruction-following SFT with latent distillation from the frozen Stage 1 teacher (section 4.2).

L = L_SFT + gamma * L_distill. The student (Stage 1 weights merged, a new adapter) sees the plain frame with
the instruction prompt; the teacher (the same weights with the student's adapter disabled) sees the track
view of the same frame with the track prompt. L_distill compares the M = H*D action latents of the last
layer: for the discrete head, the hidden states that predict the action tokens; for the OFT student, its H*D
parallel-decoding latents (OFTHead.read: the position before each placeholder under OpenVLA-OFT's layout).
The teacher stays discrete and causal.
"""

from __future__ import annotations

import torch
from torchmetrics import MeanMetric

from vista_exp.errors import VistaError
from vista_exp.models.vla import VLA
from vista_exp.stages.base import StageModule, previous_stage
from vista_exp.stages.losses import check_distill_loss, distill_loss


class DistillModule(StageModule):
    def __init__(self, vla: VLA, lr: float, gamma: float = 0.1, distill: str = "cosine", weight_decay: float = 0.0, **schedule):
        super().__init__(vla, lr, weight_decay, **schedule)
        if gamma < 0:
            raise VistaError(f"stage2.gamma={gamma} is negative", "use gamma >= 0 (the paper: 0.1; 0 gives DPO-then-SFT)")
        self.gamma, self.distill = float(gamma), check_distill_loss(distill)
        self.train_sft, self.train_distill = MeanMetric(), MeanMetric()

    def teacher_latents(self, track: dict) -> torch.Tensor:
        """[B, M, d] from the frozen teacher on the track view."""
        with previous_stage(self.vla):
            # the teacher is the discrete causal Stage 1 model whatever the student's head
            return self.vla.discrete_latents(track)

    def losses(self, batch: dict) -> dict[str, torch.Tensor]:
        """batch {"plain", "track"} of the same frames -> loss, sft and distill terms."""
        sft, student = self.vla.student_step(batch["plain"])
        if self.gamma == 0:
            # DPO-then-SFT: no teacher pass at all, so the loss is exactly the SFT loss
            return {"loss": sft, "sft": sft, "distill": torch.zeros((), device=sft.device)}
        distill = distill_loss(student, self.teacher_latents(batch["track"]), self.distill)
        return {"loss": sft + self.gamma * distill, "sft": sft, "distill": distill.detach()}

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        parts = self.losses(batch)
        b = len(batch["plain"]["input_ids"])
        self.log("train/loss", parts["loss"], prog_bar=True, batch_size=b)
        self.train_sft(parts["sft"].detach())
        self.train_distill(parts["distill"])
        self.log("train/sft_loss", self.train_sft, batch_size=b)
        self.log("train/distill_loss", self.train_distill, batch_size=b)
        return parts["loss"]

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        parts = self.losses(batch)
        b = len(batch["plain"]["input_ids"])
        for name, value in parts.items():
            self.log(
                f"val/{'loss' if name == 'loss' else name + '_loss'}", value, batch_size=b, prog_bar=name == "loss", sync_dist=True
            )  # the mean over every rank's share of the validation frames
