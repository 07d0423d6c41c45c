"""The VLA: a Llava backbone with a discrete action head (OpenVLA's action tokens).

Every stage talks to this interface only. Shapes: B batch, L tokens, M = H*D action tokens,
d hidden size, V vocabulary. A training batch carries input_ids/labels/attention_mask [B, L],
pixel_values [B, 3, S, S] and actions [B, H, D] (normalized); a prediction batch has no labels.

Logits are computed only at the M + 1 positions that predict the action tokens and the stop
token, never over the whole sequence: the full-vocabulary projection of every image and prompt
position is the dominant cost of a naive implementation and is never needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vista_exp.actions import ActionTokenizer, Normalizer
from vista_exp.data.prompts import PromptTemplate
from vista_exp.data.samples import IGNORE, SampleBuilder, collate
from vista_exp.models.backbones import BackboneSpec


@dataclass
class ActionOutput:
    """logits [B, M+1, V] and hidden [B, M+1, d] at the positions predicting targets [B, M+1]."""

    logits: torch.Tensor
    hidden: torch.Tensor
    targets: torch.Tensor


def position_ids(attention_mask: torch.Tensor) -> torch.Tensor:
    """Positions that restart at 0 after left padding: [B, L]."""
    return (attention_mask.long().cumsum(-1) - 1).clamp(min=0)


class VLA(nn.Module):
    def __init__(self, backbone: nn.Module, spec: BackboneSpec, tokenizer, normalizer: Normalizer, horizon: int,
                 prompt: PromptTemplate, n_bins: int = 256, decode_support: str = "full", temperature: float = 0.0):
        super().__init__()
        if decode_support not in ("full", "action_bins"):
            raise ValueError(f"decode_support must be 'full' or 'action_bins', not {decode_support!r}")
        self.backbone = backbone  # a LlavaForConditionalGeneration, possibly wrapped by peft
        self.spec, self.tokenizer, self.normalizer = spec, tokenizer, normalizer
        self.horizon, self.prompt = int(horizon), prompt
        self.action_tokenizer = ActionTokenizer(tokenizer.vocab_size, n_bins)
        self.decode_support, self.temperature = decode_support, float(temperature)

    # ----- structure
    @property
    def action_dim(self) -> int:
        return self.normalizer.action_dim

    @property
    def n_action_tokens(self) -> int:
        return self.horizon * self.action_dim

    @property
    def llava(self) -> nn.Module:
        """The transformers model under any peft wrapper (LoRA layers stay active inside it)."""
        get = getattr(self.backbone, "get_base_model", None)
        return get() if get is not None else self.backbone

    def sample_builder(self, augment: bool = False) -> SampleBuilder:
        s = self.spec
        return SampleBuilder(self.tokenizer, self.action_tokenizer, self.normalizer, self.horizon,
                             s.image_size, s.n_image_tokens, s.pixel_mean, s.pixel_std, augment)

    # ----- forward passes
    def vision_trains(self) -> bool:
        """Whether any weight of the vision tower or projector trains (LoRA on the LM leaves them frozen)."""
        core = self.llava.model
        return any(p.requires_grad for m in (core.vision_tower, core.multi_modal_projector) for p in m.parameters())

    def image_features(self, pixel_values: torch.Tensor):
        """The projected image tokens of pixel_values [B, 3, S, S], to pass as `image=` to several forward passes
        (the policy and the reference, chosen and rejected); gradients flow only if the vision side trains."""
        core = self.llava.model
        with torch.set_grad_enabled(torch.is_grad_enabled() and self.vision_trains()):
            return core.get_image_features(pixel_values=pixel_values.to(core.vision_tower.dtype), return_dict=True)

    def hidden_states(self, batch: dict, image=None, attention_mask: torch.Tensor | None = None,
                      positions: torch.Tensor | None = None) -> torch.Tensor:
        """Last-layer hidden states [B, L, d] (after the final norm, i.e. what the LM head reads).

        image: precomputed `image_features` (else batch["pixel_values"] is encoded); attention_mask: a float
        additive 4D mask [B, 1, L, L] replacing the causal + padding mask; positions [B, L] to go with it.
        """
        core = self.llava.model
        mask2d = batch["attention_mask"]
        kwargs = {"input_ids": batch["input_ids"], "attention_mask": mask2d if attention_mask is None else attention_mask,
                  "position_ids": position_ids(mask2d) if positions is None else positions}
        if image is None:
            kwargs["pixel_values"] = batch["pixel_values"].to(core.vision_tower.dtype)
        else:
            kwargs["mm_encoder_outputs"] = {"image": image}
        return core(**kwargs).last_hidden_state

    def token_logprob_sum(self, hidden: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
        """hidden [B, K, d] predicting ids [B, K] -> [B] summed log-probabilities (full-vocabulary softmax)."""
        logp = torch.log_softmax(self.llava.lm_head(hidden).float(), dim=-1)
        return logp.gather(-1, ids[..., None]).squeeze(-1).sum(-1)

    def target_hidden(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """Hidden states [B, M+1, d] at the positions that predict the targets [B, M+1]."""
        hidden = self.hidden_states(batch)
        targets = batch["labels"][:, 1:]
        keep = targets != IGNORE
        b = targets.shape[0]
        return hidden[:, :-1][keep].view(b, -1, hidden.shape[-1]), targets[keep].view(b, -1)

    def forward_actions(self, batch: dict) -> ActionOutput:
        """One forward pass; logits only where the M action tokens and the stop token are predicted."""
        h, t = self.target_hidden(batch)
        return ActionOutput(logits=self.llava.lm_head(h), hidden=h, targets=t)

    def encode(self, batch: dict) -> torch.Tensor:
        """Latents [B, M, d]: the hidden states that predict the M action tokens."""
        return self.target_hidden(batch)[0][:, : self.n_action_tokens]

    @staticmethod
    def sft_loss(out: ActionOutput) -> torch.Tensor:
        """Mean cross-entropy over the M action tokens and the stop token."""
        return F.cross_entropy(out.logits.flatten(0, 1).float(), out.targets.flatten())

    def loss(self, batch: dict) -> torch.Tensor:
        return self.sft_loss(self.forward_actions(batch))

    def chunk_logprob(self, batch: dict, image=None) -> torch.Tensor:
        """[B]: sum of the log-probabilities of the M action tokens (the stop token excluded)."""
        m = self.n_action_tokens
        hidden = self.hidden_states(batch, image=image)
        return self.token_logprob_sum(hidden[:, -(m + 2):-2], batch["input_ids"][:, -(m + 1):-1])

    # ----- decoding
    def _next_token(self, logits: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """logits [B, V] -> ids [B]; greedy unless temperature > 0."""
        if self.decode_support == "action_bins":
            logits = logits.clone()
            logits[:, : self.action_tokenizer.first_id] = float("-inf")
        if self.temperature <= 0:
            return logits.argmax(-1)
        probs = torch.softmax(logits.float() / self.temperature, dim=-1)
        return torch.multinomial(probs, 1, generator=generator).squeeze(-1)

    @torch.no_grad()
    def predict_tokens(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Autoregressive decoding of M action tokens with the KV cache: ids [B, M].

        batch: input_ids/attention_mask [B, L'] holding only the prompt (left-padded), pixel_values.
        """
        core, head = self.llava.model, self.llava.lm_head
        mask = batch["attention_mask"]
        pos = position_ids(mask)
        out = core(input_ids=batch["input_ids"], pixel_values=batch["pixel_values"].to(core.vision_tower.dtype),
                   attention_mask=mask, position_ids=pos, use_cache=True)
        cache, last_pos = out.cache, pos[:, -1:]
        tokens = [self._next_token(head(out.last_hidden_state[:, -1]), generator)]
        ones = mask.new_ones(mask.shape[0], 1)
        for _ in range(self.n_action_tokens - 1):
            mask, last_pos = torch.cat([mask, ones], 1), last_pos + 1
            out = core(input_ids=tokens[-1][:, None], attention_mask=mask, position_ids=last_pos,
                       cache=cache, use_cache=True)
            cache = out.cache
            tokens.append(self._next_token(head(out.last_hidden_state[:, -1]), generator))
        return torch.stack(tokens, 1)

    def tokens_to_actions(self, ids: torch.Tensor, normalized: bool = False) -> torch.Tensor:
        """ids [B, M] -> actions [B, H, D] (un-normalized unless `normalized`)."""
        a = self.action_tokenizer.decode(ids).view(ids.shape[0], self.horizon, self.action_dim)
        return a if normalized else self.normalizer.unnormalize(a)

    @torch.no_grad()
    def predict(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Action chunk [B, H, D] in the dataset's raw action units."""
        return self.tokens_to_actions(self.predict_tokens(batch, generator))

    @torch.no_grad()
    def act(self, images: list[np.ndarray], instructions: list[str]) -> np.ndarray:
        """Policy call from raw observations: images [H, W, 3] uint8 each -> chunks [B, H, D] float32."""
        builder = self.sample_builder(augment=False)
        device = next(self.parameters()).device
        batch = collate([builder.prompt_only(img, task, self.prompt) for img, task in zip(images, instructions)],
                        self.tokenizer.pad_id)
        batch = {k: v.to(device) for k, v in batch.items()}
        return self.predict(batch).cpu().numpy().astype(np.float32)
