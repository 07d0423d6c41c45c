"""Stage 1: DPO on the track-following task with in-batch preference pairs (paper section 4.1).

A batch holds B shuffled track samples (overlaid frame + track prompt + chosen chunk). The rejected chunk
of sample b is the chosen chunk of `rejected_index[b]`; the chunk likelihood is the product of the H*D
action-token probabilities; the reference is the Stage 0 model, i.e. the same weights with the Stage 1
adapter disabled (`previous_stage`).

Prefix sharing (`prefix_sharing=True`): chosen and rejected completions share the image + prompt prefix,
so both are scored in one pass over [prefix, chosen, rejected[:-1]] with a float additive 4D mask:
rejected tokens see the prefix and themselves, never the chosen ones, and their positions restart after
the prefix. The first rejected token is predicted from the last prefix position, like the first chosen
one. Because LoRA leaves the vision tower frozen, the image features are computed once per step and
reused by the policy and the reference pass.
"""

from __future__ import annotations

import torch
from torchmetrics import MeanMetric

from vista_exp.models.positions import position_ids
from vista_exp.models.vla import VLA
from vista_exp.stages.base import StageModule, previous_stage
from vista_exp.stages.losses import (
    dpo_loss,
    in_batch_rejected_index,
    other_episode_rejected_index,
)

PAIRINGS = ("neighbour", "other_episode")


def shared_prefix_inputs(
    input_ids: torch.Tensor, attention_mask: torch.Tensor, rejected: torch.Tensor, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Pack [prefix (P), chosen (M) + stop, rejected[:-1] (M-1)] for a left-padded batch.

    input_ids/attention_mask [B, L] with L = P + M + 1 (chosen actions then the stop token); rejected [B, M].
    Returns input_ids [B, L+M-1], a float additive mask [B, 1, L+M-1, L+M-1] and positions [B, L+M-1].
    """
    b, length = input_ids.shape
    m = rejected.shape[1]
    prefix = length - m - 1
    total = length + m - 1
    ids = torch.cat([input_ids, rejected[:, :-1]], 1)
    keys = torch.cat([attention_mask, attention_mask.new_ones(b, m - 1)], 1).bool()  # padding
    q = torch.arange(total, device=ids.device)
    allowed = q[None, :] <= q[:, None]  # causal
    is_rej = q >= length
    # rejected rows: the prefix and earlier rejected tokens; never the chosen block [prefix, length)
    allowed &= ~(is_rej[:, None] & (q[None, :] >= prefix) & (q[None, :] < length))
    allowed = allowed[None] & keys[:, None, :]
    allowed |= torch.eye(total, dtype=torch.bool, device=ids.device)[None]  # padded rows see themselves: no empty row
    mask = torch.zeros(b, 1, total, total, dtype=dtype, device=ids.device)
    mask.masked_fill_(~allowed[:, None], torch.finfo(dtype).min)
    pos = position_ids(attention_mask)
    positions = torch.cat([pos, pos[:, prefix : prefix + m - 1]], 1)  # rejected token i sits where chosen token i does
    return ids, mask, positions


class TrackDPOModule(StageModule):
    trained_passes = 2  # chosen and rejected (one pass with prefix sharing, twice the activations)
    heads = ("discrete",)  # DPO scores action-token likelihoods

    def __init__(
        self,
        vla: VLA,
        lr: float,
        beta: float = 0.1,
        pairing: str = "neighbour",
        prefix_sharing: bool = True,
        weight_decay: float = 0.0,
        **schedule,
    ):
        super().__init__(vla, lr, weight_decay, **schedule)
        if pairing not in PAIRINGS:
            raise ValueError(f"stage1.pairing must be one of {PAIRINGS}, not {pairing!r}")
        self.beta, self.pairing, self.prefix_sharing = float(beta), pairing, bool(prefix_sharing)
        self.metrics = torch.nn.ModuleDict(
            {
                f"{split}_{name}": MeanMetric()
                for split in ("train", "val")
                for name in ("reward_accuracy", "reward_margin", "logp_chosen", "logp_rejected")
            }
        )

    def rejected_index(self, batch: dict) -> torch.Tensor:
        b = batch["input_ids"].shape[0]
        if self.pairing == "other_episode":
            in_batch_rejected_index(b)  # the same even-batch requirement
            return other_episode_rejected_index(batch["episode"].cpu()).to(batch["input_ids"].device)
        return in_batch_rejected_index(b).to(batch["input_ids"].device)

    def _scores(self, batch: dict, image, rejected: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(log pi(chosen), log pi(rejected)) [B] under whatever adapter state is active."""
        vla, m = self.vla, self.vla.n_action_tokens
        ids, mask = batch["input_ids"], batch["attention_mask"]
        chosen = ids[:, -(m + 1) : -1]
        if self.prefix_sharing:
            dtype = next(vla.llava.parameters()).dtype
            packed, mask4d, positions = shared_prefix_inputs(ids, mask, rejected, dtype)
            h = vla.hidden_states(
                {"input_ids": packed, "attention_mask": mask, "pixel_values": batch["pixel_values"]},
                image=image,
                attention_mask=mask4d,
                positions=positions,
            )
            length = ids.shape[1]
            h_chosen = h[:, length - m - 2 : length - 2]
            h_rejected = torch.cat([h[:, length - m - 2 : length - m - 1], h[:, length:]], 1)
            return vla.token_logprob_sum(h_chosen, chosen), vla.token_logprob_sum(h_rejected, rejected)
        # two completions as a batch of 2B sequences, [chosen; rejected]
        both = {
            "input_ids": torch.cat([ids, torch.cat([ids[:, : -(m + 1)], rejected, ids[:, -1:]], 1)]),
            "attention_mask": torch.cat([mask, mask]),
            "pixel_values": torch.cat([batch["pixel_values"]] * 2),
        }
        if image is not None:
            image = type(image)(pooler_output=list(image.pooler_output) * 2)
        logp = vla.chunk_logprob(both, image=image)
        return logp[: len(ids)], logp[len(ids) :]

    def activation_load(self, seq_len: int) -> tuple[int, int]:
        # prefix sharing: one pass over [prefix, chosen + stop, rejected[:-1]] with the image encoded once; else a
        # batch of [chosen; rejected] sequences, each with its image (the reference keeps nothing)
        m = self.vla.n_action_tokens
        return (seq_len + m - 1, 1) if self.prefix_sharing else (2 * seq_len, 2)

    def logprobs(self, batch: dict) -> dict[str, torch.Tensor]:
        """Policy and reference log-likelihoods [B] of the chosen and the in-batch rejected chunks."""
        m = self.vla.n_action_tokens
        rejected = batch["input_ids"][:, -(m + 1) : -1][self.rejected_index(batch)]
        image = None if self.vla.vision_trains() else self.vla.image_features(batch["pixel_values"])
        pi_c, pi_r = self._scores(batch, image, rejected)
        with previous_stage(self.vla):
            ref_c, ref_r = self._scores(batch, image, rejected)
        return {"pi_chosen": pi_c, "pi_rejected": pi_r, "ref_chosen": ref_c, "ref_rejected": ref_r}

    def _step(self, batch: dict, split: str) -> torch.Tensor:
        lp = self.logprobs(batch)
        loss, chosen, rejected = dpo_loss(lp["pi_chosen"], lp["pi_rejected"], lp["ref_chosen"], lp["ref_rejected"], self.beta)
        b = len(batch["input_ids"])
        self.log(f"{split}/loss", loss, prog_bar=True, batch_size=b, sync_dist=split == "val")
        values = {
            "reward_accuracy": (chosen > rejected).float().mean(),
            "reward_margin": (chosen - rejected).mean(),
            "logp_chosen": lp["pi_chosen"].detach().mean(),
            "logp_rejected": lp["pi_rejected"].detach().mean(),
        }
        for name, value in values.items():
            metric = self.metrics[f"{split}_{name}"]
            metric(value)
            self.log(f"{split}/{name}", metric, batch_size=b, prog_bar=name == "reward_accuracy")
        return loss

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        if len(batch["input_ids"]) >= 2 and len(batch["input_ids"]) % 2 == 0:
            self._step(batch, "val")
