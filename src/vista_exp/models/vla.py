"""The VLA: a Llava backbone with a discrete head (OpenVLA's action tokens) or a continuous one (OpenVLA-OFT).

Every stage talks to this interface only. Shapes: B batch, L tokens, M = H*D action tokens,
d hidden size, V vocabulary. A training batch carries input_ids/labels/attention_mask [B, L],
pixel_values [B, 3, S, S] and actions [B, H, D] (normalized); a prediction batch has no labels.

Logits are computed only at the M + 1 positions that predict the action tokens and the stop
token, never over the whole sequence: the full-vocabulary projection of every image and prompt
position is the dominant cost of a naive implementation and is never needed.

The head (models/heads.py, `head._target_`) decides where the action latents are read, the SFT loss and the
prediction: DiscreteHead decodes action tokens, OFTHead regresses placeholders' latents in one pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vista_exp.actions.normalizer import Normalizer
from vista_exp.actions.tokenizer import ActionTokenizer
from vista_exp.data.prompts import PromptTemplate
from vista_exp.data.samples import IGNORE, SampleBuilder, collate
from vista_exp.models.backbones import BackboneSpec
from vista_exp.models.draws import per_row
from vista_exp.models.heads import ActionHead, DiscreteHead, build_head
from vista_exp.models.positions import position_ids
from vista_exp.models.visual_conditioning import chunks_and_vc


@dataclass
class ActionOutput:
    """logits [B, M+1, V] and hidden [B, M+1, d] at the positions predicting targets [B, M+1]."""

    logits: torch.Tensor
    hidden: torch.Tensor
    targets: torch.Tensor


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
        self.head: ActionHead = DiscreteHead()
        self.action_head: nn.Module | None = None  # the head's parameters (OFTHead.install), kept here for stable names
        self.placeholder: nn.Parameter | None = None
        self.compiled_decoder = None  # set by compile_decoding (evaluation only: it freezes the weights)

    def set_head(self, cfg) -> None:
        """Switch to the head a config names (head._target_); a head with parameters gets fresh ones."""
        self.head = build_head(cfg)
        self.freeze_unused()
        self.head.install(self)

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

        self.backbone = next_stage_adapter(self.backbone, lora_cfg, self.head.unused)
        self.freeze_unused()

    def freeze_unused(self) -> None:
        """What the head never runs (OFT: the LM's vocabulary projection) must not train: a trainable parameter
        without a gradient stops DDP."""
        for name, p in self.llava.named_parameters():
            if name.startswith(self.head.unused):
                p.requires_grad_(False)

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
        """Latents [B, M, d] at the M = H*D action positions, where the head reads them."""
        return self.head.latents(self, batch)

    @staticmethod
    def sft_loss(out: ActionOutput) -> torch.Tensor:
        """Mean cross-entropy over the M action tokens and the stop token."""
        return F.cross_entropy(out.logits.flatten(0, 1).float(), out.targets.flatten())

    def loss(self, batch: dict) -> torch.Tensor:
        """The head's SFT loss."""
        return self.student_step(batch)[0]

    def student_step(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(SFT loss, latents [B, M, d]) from one pass: what Stage 0 and the Stage 2 student train on."""
        return self.head.student_step(self, batch)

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

    def prefill(self, batch: dict):
        """The prompt and image pass, which every decoding shares: (its DynamicCache, keys [B, H_kv, L', hd] per
        layer; positions [B, L']; the last prompt position's hidden state [B, D])."""
        core = self.llava.model
        mask = batch["attention_mask"]
        pos = position_ids(mask)
        out = core(
            input_ids=batch["input_ids"],
            pixel_values=batch["pixel_values"].to(core.vision_tower.dtype),
            attention_mask=mask,
            position_ids=pos,
            use_cache=True,
        )
        return out.cache, pos, out.last_hidden_state[:, -1]

    def prompt_pass(self, batch: dict):
        """The prompt and image pass that decode runs: the reference's prefill, or with compile_decoding the
        compiled prompt pass, which keeps the keys and values in its own cache (the DynamicCache is then None)."""
        compiled = self.compiled_decoder
        if compiled is None:
            return self.prefill(batch)
        mask = batch["attention_mask"]
        pos = position_ids(mask)
        return None, pos, compiled.prefill(self.prompt_embeddings(batch), mask, pos, self.n_action_tokens)

    def prompt_embeddings(self, batch: dict) -> torch.Tensor:
        """The language model's input for a prompt-only batch: the text embeddings [B, L', d] with the projected
        image tokens in the image placeholders' places (what the Llava model's forward hands its LM)."""
        core = self.llava.model
        ids = batch["input_ids"]
        embeds = core.get_input_embeddings()(ids)
        image = torch.cat(list(self.image_features(batch["pixel_values"]).pooler_output)).to(embeds.dtype)
        return embeds.masked_scatter(core.get_placeholder_mask(ids, embeds, image), image)

    def decode(self, batch: dict, pick, rows: torch.Tensor | None = None) -> torch.Tensor:
        """Autoregressive decoding of M tokens with the KV cache: ids [R, M], `pick(logits [R, V]) -> ids [R]`.

        batch: input_ids/attention_mask [B, L'] holding only the prompt (left-padded), pixel_values [B, 3, S, S].
        rows [R]: the prompt each decoded sequence continues (default: each prompt once). The prompt and image
        pass runs once per prompt, and sequences that share a prompt start from copies of its KV cache. With
        compile_decoding, the prompt pass and the steps are models/decoding.py's."""
        core, head = self.llava.model, self.llava.lm_head
        embed, lm = core.get_input_embeddings(), core.language_model
        mask = batch["attention_mask"]
        cache, pos, last = self.prompt_pass(batch)
        last_pos = pos[:, -1:]
        if rows is not None:
            if cache is not None:
                cache.reorder_cache(rows)
            mask, last_pos, last = mask[rows], last_pos[rows], last[rows]
        tokens = [pick(head(last))]
        if self.compiled_decoder is not None:
            return self.compiled_decoder.decode(tokens[0], mask, last_pos, self.n_action_tokens, pick, rows)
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

    def compile_decoding(self, autotune: bool = True) -> bool:
        """Decode action tokens with the compiled one-token step (models/decoding.py) from now on; the weights
        must not change afterwards (they are folded into the compiled code). False where the head decodes no
        tokens or the language model is not Llama-structured, and decoding stays the reference loop."""
        from vista_exp.models.decoding import CompiledDecoder, llama_layers

        lm = self.llava.model.language_model
        if not self.head.tokens or not llama_layers(lm):
            return False
        device = next(self.parameters()).device
        self.compiled_decoder = CompiledDecoder(lm, self.llava.model.get_input_embeddings(), self.llava.lm_head, device, autotune)
        return True

    def warm_decoding(self, max_batch: int) -> None:
        """Compile now the step for every batch size up to max_batch (1, 2, 4, ...), on a blank frame: the
        compilation then happens before an evaluation starts, not in the middle of its first episodes."""
        from vista_exp.models.decoding import padded_batch

        size, blank = 1, np.zeros((self.spec.image_size, self.spec.image_size, 3), np.uint8)
        while size <= padded_batch(max_batch):
            self.predict_tokens(self.prompt_batch([blank] * size, ["warm up"] * size))
            size *= 2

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
        """Action chunk [B, H, D] in normalized units from a prompt-only batch, as the head predicts it."""
        return self.head.predict_normalized(self, batch, generator)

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
