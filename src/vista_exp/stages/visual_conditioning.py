"""Visual conditioning during training: a torchmetrics Metric averaging the VC curve over frames, the fixed
frames a stage is measured on, and the Lightning callback that logs the curve at validations and writes every
curve to <stage folder>/visual_conditioning.json. The measurement itself is models/visual_conditioning.py."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import torch
from torchmetrics import Metric

from vista_exp.fileio import write_json
from vista_exp.models.visual_conditioning import visual_conditioning


class VisualConditioningMetric(Metric):
    """Mean VC per action-token position over the frames it is updated with: compute() -> [M]."""

    full_state_update = False

    def __init__(self, n_tokens: int, **kwargs):
        super().__init__(**kwargs)
        self.add_state("total", default=torch.zeros(n_tokens, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, vc: torch.Tensor) -> None:
        """vc [B, M]."""
        self.total += vc.double().sum(0)
        self.count += vc.shape[0]

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp(min=1)).float()


def fixed_frames(dataset, n_frames: int) -> dict:
    """A prompt-only batch of n evenly spaced frames of a stage's dataset, each in that stage's view
    (plain + instruction prompt, or overlay + track prompt; the plain view of a paired dataset)."""
    from torch.utils.data import ConcatDataset

    from vista_exp.data.samples import PairedFrameDataset, collate

    if isinstance(dataset, PairedFrameDataset):
        dataset = dataset.plain
    if isinstance(dataset, ConcatDataset):
        dataset = dataset.datasets[0]
    picks = torch.linspace(0, len(dataset) - 1, min(n_frames, len(dataset))).round().long().tolist()
    samples = []
    for i in picks:
        e, t = (int(x) for x in dataset.index[i])
        image, prompt = dataset.view(e, t)
        samples.append(dataset.builder.prompt_only(image, dataset.store.attrs(e)["language"], prompt))
    return collate(samples, dataset.builder.tokenizer.pad_id)


class VisualConditioningCallback(L.Callback):
    """Logs the VC curve on a fixed set of frames every `every_n_val` validations and writes every curve to
    <stage folder>/visual_conditioning.json at the end of training (the per-stage plot reads it)."""

    def __init__(self, frames: dict, view: str, every_n_val: int = 1, seed: int = 0, greedy: bool = False, support: str = "full"):
        self.frames, self.view, self.every = frames, view, max(1, int(every_n_val))
        self.seed, self.greedy, self.support = int(seed), bool(greedy), support
        self.checks, self.curves = 0, []

    def measure(self, pl_module) -> torch.Tensor:
        vla = pl_module.vla
        device = next(vla.parameters()).device
        batch = {k: v.to(device) for k, v in self.frames.items()}
        generator = torch.Generator(device=device).manual_seed(self.seed)  # the same draws at every check
        metric = VisualConditioningMetric(vla.n_action_tokens).to(device)
        was_training = vla.training
        vla.eval()
        metric.update(visual_conditioning(vla, batch, generator, self.greedy, self.support))
        vla.train(was_training)
        return metric.compute().cpu()

    def state_dict(self) -> dict:
        """Kept in a stage's mid-stage checkpoints, so a resumed stage's curve keeps its earlier points."""
        return {"checks": self.checks, "curves": self.curves}

    def load_state_dict(self, state: dict) -> None:
        self.checks, self.curves = int(state["checks"]), list(state["curves"])

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking:
            return
        self.checks += 1
        if self.checks % self.every:
            return
        curve = self.measure(pl_module)
        self.curves.append({"step": int(trainer.global_step), "vc": curve.tolist()})
        d = pl_module.vla.action_dim
        pl_module.log_dict(
            {"vc/mean": curve.mean().item(), "vc/first_action": curve[:d].mean().item(), "vc/last_action": curve[-d:].mean().item()}
        )

    def on_fit_end(self, trainer, pl_module) -> None:
        if not self.curves or self.curves[-1]["step"] != trainer.global_step:
            self.curves.append({"step": int(trainer.global_step), "vc": self.measure(pl_module).tolist()})
        if not trainer.is_global_zero:  # every rank measures the same frames; one writes
            return
        write_json(
            Path(trainer.default_root_dir) / "visual_conditioning.json",
            {
                "view": self.view,
                "frames": int(self.frames["input_ids"].shape[0]),
                "support": self.support,
                "greedy": self.greedy,
                "action_dim": pl_module.vla.action_dim,
                "curves": self.curves,
            },
        )
