"""The VLA: a Llava backbone with a discrete head (OpenVLA's action tokens) or a continuous one (OpenVLA-OFT).

Every stage talks to this interface only. Shapes: B batch, L tokens, M = H*D action tokens,
d hidden size, V vocabulary. A training batch carries input_ids/labels/attention_mask [B, L],
pixel_values [B, 3, S, S] and actions [B, H, D] (normalized); a prediction batch has no labels.

Logits are computed only at the M + 1 positions that predict the action tokens and the stop
token, never over the whole sequence: the full-vocabulary projection of every image and prompt
position is the dominant cost of a naive implementation and is never needed.

With `head=oft` the M action positions hold placeholders (zero input embeddings by default, or one
learned embedding) and one forward pass gives the M latents that the MLP head regresses. Two attention
layouts (`head.attention`), each a float additive 4D mask:
  - openvla_oft (OpenVLA-OFT's own code): [prefix, M placeholders, stop token], every position attends to
    every other in both directions, and the latents are read at the position before each placeholder (the
    last prompt token and the first M-1 placeholders), where a causal LM would predict the action token;
  - causal_prefix: [prefix, M placeholders], the prefix stays causal, the action block sees the prefix and
    itself in both directions, and the latents are read at the placeholders.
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
from vista_exp.models.draws import per_row
from vista_exp.models.heads import OFTActionHead
from vista_exp.models.visual_conditioning import chunks_and_vc

HEADS = ("discrete", "oft")
PLACEHOLDERS = ("zero", "learned")
OFT_ATTENTION = ("openvla_oft", "causal_prefix")


@dataclass
class ActionOutput:
    """logits [B, M+1, V] and hidden [B, M+1, d] at the positions predicting targets [B, M+1]."""

    logits: torch.Tensor
    hidden: torch.Tensor
    targets: torch.Tensor


def position_ids(attention_mask: torch.Tensor) -> torch.Tensor:
    """Positions that restart at 0 after left padding: [B, L]."""
    return (attention_mask.long().cumsum(-1) - 1).clamp(min=0)


def unused_for_head(head: str) -> tuple[str, ...]:
    """Module-name prefixes of the backbone that never run with `head` (the OFT head never runs lm_head)."""
    return () if head == "discrete" else ("lm_head.",)


class VLA(nn.Module):
    def __init__(
        self,
        backbone: nn.Module,
        spec: BackboneSpec,
        tokenizer,
        normalizer: Normalizer,
        horizon: int,
        prompt: PromptTemplate,
        n_bins: int = 256,
        decode_support: str = "full",
        temperature: float = 0.0,
    ):
        super().__init__()
        if decode_support not in ("full", "action_bins"):
            raise ValueError(f"decode_support must be 'full' or 'action_bins', not {decode_support!r}")
        self.backbone = backbone  # a LlavaForConditionalGeneration, possibly wrapped by peft
        self.spec, self.tokenizer, self.normalizer = spec, tokenizer, normalizer
        self.horizon, self.prompt = int(horizon), prompt
        self.action_tokenizer = ActionTokenizer(tokenizer.vocab_size, n_bins)
        self.decode_support, self.temperature = decode_support, float(temperature)
        self.head_name = "discrete"
        self.action_head: nn.Module | None = None
        self.placeholder: nn.Parameter | None = None
        self.oft_attention = "openvla_oft"

    def set_head(self, cfg) -> None:
        """Switch to the head a config names; `oft` adds a fresh MLP head (and a learned placeholder if chosen)."""
        name = str(cfg.name)
        if name not in HEADS:
            raise ValueError(f"head must be one of {HEADS}, not {name!r}")
        self.head_name = name
        if name == "discrete":
            self.action_head, self.placeholder = None, None
            return
        if str(cfg.placeholder) not in PLACEHOLDERS:
            raise ValueError(f"head.placeholder must be one of {PLACEHOLDERS}, not {cfg.placeholder!r}")
        attention = str(cfg.attention)
        if attention not in OFT_ATTENTION:
            raise ValueError(f"head.attention must be one of {OFT_ATTENTION}, not {attention!r}")
        self.oft_attention = attention
        self.freeze_unused()
        d = self.llava.config.text_config.hidden_size
        device = next(self.backbone.parameters()).device
        self.action_head = OFTActionHead(d, self.action_dim, cfg.get("hidden"), str(cfg.mlp)).to(device)
        self.placeholder = nn.Parameter(torch.zeros(d, device=device)) if cfg.placeholder == "learned" else None

    def __setstate__(self, state) -> None:
        """Unpickled in another process (ddp_spawn's workers): transformers registers what each model class can
        record (hidden states) only in __init__, which unpickling skips, so the Llava's vision features would come
        back empty; register them again and let the capture hooks be installed afresh."""
        super().__setstate__(state)
        from transformers import PreTrainedModel
        from transformers.utils import output_capturing

        for module in self.modules():
            if isinstance(module, PreTrainedModel):
                output_capturing._CAN_RECORD_REGISTRY[module] = module._can_record_outputs
                module.__dict__.pop("_output_capturing_hooks_installed", None)

    def new_adapter(self, lora_cfg) -> None:
        """The next stage's start: the current weights (adapter merged) frozen, a fresh LoRA adapter on top."""
        from vista_exp.models.lora import next_stage_adapter

        self.backbone = next_stage_adapter(self.backbone, lora_cfg, unused_for_head(self.head_name))
        self.freeze_unused()

    def freeze_unused(self) -> None:
        """The OFT head reads hidden states, so the LM's vocabulary projection never runs: it must not train (a
        trainable parameter without a gradient stops DDP)."""
        if self.head_name != "discrete":
            self.llava.lm_head.requires_grad_(False)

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
        return SampleBuilder(
            self.tokenizer,
            self.action_tokenizer,
            self.normalizer,
            self.horizon,
            s.image_size,
            s.n_image_tokens,
            s.pixel_mean,
            s.pixel_std,
            augment,
            s.resize,
        )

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

    def hidden_states(
        self, batch: dict, image=None, attention_mask: torch.Tensor | None = None, positions: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Last-layer hidden states [B, L, d] (after the final norm, i.e. what the LM head reads).

        image: precomputed `image_features` (else batch["pixel_values"] is encoded); attention_mask: a float
        additive 4D mask [B, 1, L, L] replacing the causal + padding mask; positions [B, L] to go with it.
        """
        core = self.llava.model
        mask2d = batch["attention_mask"]
        kwargs = {
            "input_ids": batch["input_ids"],
            "attention_mask": mask2d if attention_mask is None else attention_mask,
            "position_ids": position_ids(mask2d) if positions is None else positions,
        }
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

    def discrete_latents(self, batch: dict) -> torch.Tensor:
        """[B, M, d]: the causal hidden states that predict the M action tokens (the discrete head's latents)."""
        return self.target_hidden(batch)[0][:, : self.n_action_tokens]

    def encode(self, batch: dict) -> torch.Tensor:
        """Latents [B, M, d] at the M = H*D action positions: those predicting the action tokens (discrete),
        or the placeholders (OFT)."""
        return self.discrete_latents(batch) if self.head_name == "discrete" else self.oft_latents(batch)

    # ----- the OFT head
    @property
    def oft_trailing(self) -> int:
        """Tokens after the M placeholders: OpenVLA-OFT keeps the stop token there (it is in every training
        sequence, and with bidirectional attention every position sees it)."""
        return 1 if self.oft_attention == "openvla_oft" else 0

    def oft_mask(self, attention_mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """[B, L] padding mask of [prefix, M placeholders, trailing] -> float additive [B, 1, L, L]: all
        non-padded positions in both directions (openvla_oft), or a causal prefix with a bidirectional action
        block that sees the whole prefix (causal_prefix)."""
        b, length = attention_mask.shape
        q = torch.arange(length, device=attention_mask.device)
        if self.oft_attention == "openvla_oft":
            allowed = torch.ones(length, length, dtype=torch.bool, device=q.device)
        else:
            action = q >= length - self.n_action_tokens
            allowed = (q[None, :] <= q[:, None]) | (action[:, None] & action[None, :])
        allowed = allowed[None] & attention_mask.bool()[:, None, :]
        allowed |= torch.eye(length, dtype=torch.bool, device=q.device)[None]  # padded rows see themselves
        mask = torch.zeros(b, 1, length, length, dtype=dtype, device=q.device)
        return mask.masked_fill_(~allowed[:, None], torch.finfo(dtype).min)

    def oft_hidden(self, input_ids: torch.Tensor, attention_mask: torch.Tensor, pixel_values: torch.Tensor) -> torch.Tensor:
        """One pass over input_ids [B, L] = [prefix, M placeholders, `oft_trailing` tokens] -> hidden [B, L, d]
        (the placeholders' ids are not read: their input embeddings are zero or the learned vector)."""
        core = self.llava.model
        embeds = core.get_input_embeddings()(input_ids)
        image = self.image_features(pixel_values)
        feats = torch.cat(list(image.pooler_output), 0).to(embeds.dtype)
        embeds = embeds.masked_scatter((input_ids == self.llava.config.image_token_id)[..., None], feats)
        m, end = self.n_action_tokens, embeds.shape[1] - self.oft_trailing
        fill = (
            torch.zeros_like(embeds[:, end - m : end]) if self.placeholder is None else self.placeholder.expand_as(embeds[:, end - m : end])
        )
        embeds = torch.cat([embeds[:, : end - m], fill, embeds[:, end:]], 1)
        out = core.language_model(
            inputs_embeds=embeds, attention_mask=self.oft_mask(attention_mask, embeds.dtype), position_ids=position_ids(attention_mask)
        )
        return out.last_hidden_state

    def oft_read(self, hidden: torch.Tensor) -> torch.Tensor:
        """hidden [B, L, d] of oft_hidden -> the M latents [B, M, d]: at the position before each placeholder
        (openvla_oft), or at the placeholders (causal_prefix)."""
        m, end = self.n_action_tokens, hidden.shape[1] - self.oft_trailing
        shift = 1 if self.oft_attention == "openvla_oft" else 0
        return hidden[:, end - m - shift : end - shift]

    def oft_latents(self, batch: dict) -> torch.Tensor:
        """[B, M, d] from a training batch [prefix, M action tokens, stop]: the action tokens become placeholders
        (their ids are not read), the stop token stays only where the layout keeps it."""
        cut = batch["input_ids"].shape[1] - 1 + self.oft_trailing
        ids, mask = batch["input_ids"][:, :cut], batch["attention_mask"][:, :cut]
        return self.oft_read(self.oft_hidden(ids, mask, batch["pixel_values"]))

    def oft_loss(self, latents: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """L1 between the head's output on latents [B, M, d] and normalized actions [B, H, D]."""
        return (self.action_head(latents) - actions).abs().mean()

    @staticmethod
    def sft_loss(out: ActionOutput) -> torch.Tensor:
        """Mean cross-entropy over the M action tokens and the stop token."""
        return F.cross_entropy(out.logits.flatten(0, 1).float(), out.targets.flatten())

    def loss(self, batch: dict) -> torch.Tensor:
        """The SFT loss of the head: cross-entropy on action tokens, or L1 on normalized actions (OFT)."""
        return self.student_step(batch)[0]

    def student_step(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(SFT loss, latents [B, M, d]) from one pass: what Stage 0 and the Stage 2 student train on."""
        if self.head_name == "oft":
            latents = self.oft_latents(batch)
            return self.oft_loss(latents, batch["actions"]), latents
        out = self.forward_actions(batch)
        return self.sft_loss(out), out.hidden[:, : self.n_action_tokens]

    def chunk_logprob(self, batch: dict, image=None) -> torch.Tensor:
        """[B]: sum of the log-probabilities of the M action tokens (the stop token excluded)."""
        m = self.n_action_tokens
        hidden = self.hidden_states(batch, image=image)
        return self.token_logprob_sum(hidden[:, -(m + 2) : -2], batch["input_ids"][:, -(m + 1) : -1])

    # ----- decoding
    def next_token(self, logits: torch.Tensor, generator, temperature: float | None = None, support: str | None = None) -> torch.Tensor:
        """logits [B, V] -> ids [B]; greedy unless temperature > 0 (default: the policy's temperature and support)."""
        temperature = self.temperature if temperature is None else temperature
        support = self.decode_support if support is None else support
        offset = self.action_tokenizer.first_id if support == "action_bins" else 0
        # action_bins: exactly the 256 bin ids (a padded embedding has rows past them, e.g. OpenVLA's 32000..32063)
        end = self.action_tokenizer.vocab_size if support == "action_bins" else logits.shape[-1]
        logits = logits[:, offset:end].float()
        if temperature > 0:
            # Gumbel-max: argmax(l/T + G) is an exact draw from softmax(l/T), without multinomial's per-call cost
            u = per_row(torch.rand, logits.shape, generator, logits.device).clamp_(1e-20, 1.0)
            logits = logits / temperature - torch.log(-torch.log(u))
        return logits.argmax(-1) + offset

    def decode(self, batch: dict, pick, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Autoregressive decoding of M tokens with the KV cache: ids [R, M], `pick(logits [R, V]) -> ids [R]`.

        batch: input_ids/attention_mask [B, L'] holding only the prompt (left-padded), pixel_values [B, 3, S, S].
        rows [R]: the prompt each decoded sequence continues (default: each prompt once). The prompt and image
        pass runs once per prompt, and sequences that share a prompt start from copies of its KV cache."""
        core, head = self.llava.model, self.llava.lm_head
        embed, lm = core.get_input_embeddings(), core.language_model
        mask = batch["attention_mask"]
        pos = position_ids(mask)
        out = core(
            input_ids=batch["input_ids"],
            pixel_values=batch["pixel_values"].to(core.vision_tower.dtype),
            attention_mask=mask,
            position_ids=pos,
            use_cache=True,
        )
        cache, last_pos, last = out.cache, pos[:, -1:], out.last_hidden_state[:, -1]
        if rows is not None:
            cache.reorder_cache(rows)
            mask, last_pos, last = mask[rows], last_pos[rows], last[rows]
        tokens = [pick(head(last))]
        ones = mask.new_ones(mask.shape[0], 1)
        unpadded = bool(mask.all())  # then a one-token step needs no mask at all (transformers skips building one)
        for _ in range(self.n_action_tokens - 1):
            mask, last_pos = torch.cat([mask, ones], 1), last_pos + 1
            # action tokens carry no image: the language model alone, skipping the multimodal wrapper's checks
            out = lm(
                inputs_embeds=embed(tokens[-1][:, None]),
                attention_mask=None if unpadded else mask,
                position_ids=last_pos,
                cache=cache,
                use_cache=True,
            )
            cache = out.cache
            tokens.append(pick(head(out.last_hidden_state[:, -1])))
        return torch.stack(tokens, 1)

    @torch.no_grad()
    def predict_tokens(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """The policy's action tokens [B, M] for a prompt-only batch (its temperature and decode support)."""
        return self.decode(batch, lambda logits: self.next_token(logits, generator))

    def tokens_to_actions(self, ids: torch.Tensor, normalized: bool = False) -> torch.Tensor:
        """ids [B, M] -> actions [B, H, D] (un-normalized unless `normalized`)."""
        a = self.action_tokenizer.decode(ids).view(ids.shape[0], self.horizon, self.action_dim)
        return a if normalized else self.normalizer.unnormalize(a)

    @torch.no_grad()
    def predict_normalized(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Action chunk [B, H, D] in normalized units from a prompt-only batch: autoregressive decoding (discrete)
        or one forward pass over [prompt, M placeholders] (OFT)."""
        if self.head_name == "discrete":
            return self.tokens_to_actions(self.predict_tokens(batch, generator), normalized=True)
        ids, mask = batch["input_ids"], batch["attention_mask"]
        b, m = ids.shape[0], self.n_action_tokens
        tail = [ids.new_full((b, m), self.tokenizer.pad_id)]  # placeholder ids are never read
        if self.oft_trailing:
            tail.append(ids.new_full((b, 1), self.tokenizer.eos_id))
        ids = torch.cat([ids, *tail], 1)
        mask = torch.cat([mask, mask.new_ones(b, m + self.oft_trailing)], 1)
        latents = self.oft_read(self.oft_hidden(ids, mask, batch["pixel_values"]))
        return self.action_head(latents).clamp(-1, 1)

    @torch.no_grad()
    def predict(self, batch: dict, generator: torch.Generator | None = None) -> torch.Tensor:
        """Action chunk [B, H, D] in the dataset's raw action units."""
        return self.normalizer.unnormalize(self.predict_normalized(batch, generator))

    def prompt_batch(self, images: list[np.ndarray], instructions: list[str]) -> dict:
        """Raw observations -> a prompt-only batch on the policy's device: input_ids/attention_mask [B, L']
        (left-padded), pixel_values [B, 3, S, S]."""
        builder = self.sample_builder(augment=False)
        device = next(self.parameters()).device
        batch = collate([builder.prompt_only(img, task, self.prompt) for img, task in zip(images, instructions)], self.tokenizer.pad_id)
        return {k: v.to(device) for k, v in batch.items()}

    @torch.no_grad()
    def act(self, images: list[np.ndarray], instructions: list[str]) -> np.ndarray:
        """Policy call from raw observations: images [H, W, 3] uint8 each -> chunks [B, H, D] float32."""
        return self.predict(self.prompt_batch(images, instructions)).cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def act_and_measure(
        self, images: list[np.ndarray], instructions: list[str], rows: list[int], generators: list
    ) -> tuple[np.ndarray, torch.Tensor]:
        """act(), plus the visual conditioning [len(rows), M] of the observations `rows` (one seeded generator
        each), measured in the chunks' own decoding loop (models/visual_conditioning.chunks_and_vc)."""
        if not rows:
            return self.act(images, instructions), torch.zeros(0, self.n_action_tokens)
        ids, vc = chunks_and_vc(self, self.prompt_batch(images, instructions), rows, list(generators))
        return self.tokens_to_actions(ids).cpu().numpy().astype(np.float32), vc.cpu()
