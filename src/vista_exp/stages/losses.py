"""The losses of Stages 1 and 2, as pure functions of tensors.

Stage 1 (paper section 4.1): in a shuffled batch of even size B, the rejected chunk of sample b is the
chosen chunk of its neighbour (1-indexed: b+1 for odd b, b-1 for even b), and the loss is DPO's sigmoid
loss on the chunk log-likelihoods under the policy and the frozen reference.
Stage 2 (section 4.2): L = L_SFT + gamma * L_distill between student and teacher action latents.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vista_exp.errors import VistaError

DISTILL_LOSSES = ("cosine", "l2")


def in_batch_rejected_index(batch_size: int) -> torch.Tensor:
    """[B]: index of the sample whose chosen chunk is b's rejected chunk, [1, 0, 3, 2, ...]."""
    if batch_size < 2 or batch_size % 2:
        raise VistaError(
            f"in-batch pairing needs an even batch of at least 2, got {batch_size}",
            "set an even per-device batch size for Stage 1 (the train loader drops the last odd batch)",
        )
    return torch.arange(batch_size) ^ 1


def other_episode_rejected_index(episodes: torch.Tensor) -> torch.Tensor:
    """[B]: for each b, the nearest later sample (cyclically) from another episode.

    An extension beyond the paper (`stage1.pairing=other_episode`): neighbouring frames of one episode
    carry nearly the same chunk, so pairing them gives near-identical chosen and rejected chunks.
    """
    b = len(episodes)
    index = torch.empty(b, dtype=torch.long)
    for i in range(b):
        for shift in range(1, b):
            j = (i + shift) % b
            if episodes[j] != episodes[i]:
                index[i] = j
                break
        else:
            raise VistaError(
                "stage1.pairing=other_episode found a batch whose samples all come from one episode",
                "use more episodes, a larger batch, or stage1.pairing=neighbour",
            )
    return index


def dpo_loss(
    pi_chosen: torch.Tensor, pi_rejected: torch.Tensor, ref_chosen: torch.Tensor, ref_rejected: torch.Tensor, beta: float = 0.1
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Sigmoid DPO on chunk log-likelihoods [B]: (mean loss, chosen rewards [B], rejected rewards [B]).

    reward = beta * (log pi - log pi_ref); loss = -log sigmoid(reward_chosen - reward_rejected).
    """
    chosen = beta * (pi_chosen - ref_chosen)
    rejected = beta * (pi_rejected - ref_rejected)
    return -F.logsigmoid(chosen - rejected).mean(), chosen.detach(), rejected.detach()


def check_distill_loss(kind: str) -> str:
    if kind not in DISTILL_LOSSES:
        raise VistaError(f"unknown distill_loss {kind!r}", f"use distill_loss={' or distill_loss='.join(DISTILL_LOSSES)}")
    return kind


def distill_loss(student: torch.Tensor, teacher: torch.Tensor, kind: str = "cosine") -> torch.Tensor:
    """Student and teacher latents [B, M, d] -> scalar.

    cosine: negative mean cosine similarity over the B*M latents (the paper's default).
    l2: mean Euclidean distance ||s - t||_2 over the B*M latents (the paper's "L2 distance" variant).
    """
    if student.shape != teacher.shape:
        raise ValueError(f"student latents {list(student.shape)} and teacher latents {list(teacher.shape)} differ")
    s, t = student.float(), teacher.float()
    if check_distill_loss(kind) == "cosine":
        return -F.cosine_similarity(s, t, dim=-1).mean()
    return (s - t).norm(dim=-1).mean()
