"""Action heads (ActionHead): OpenVLA's discrete action tokens (DiscreteHead) and OpenVLA-OFT's continuous head
(OFTHead: parallel decoding, an MLP on the action latents, L1 regression).

OFT's H*D action latents [B, H*D, d] (one per action dimension, read at the placeholder positions of one
forward pass) are grouped per action step, [B, H, D*d], and mapped to that step's D normalized actions.

`kind=residual` (the default) is OpenVLA-OFT's L1 regression head: LayerNorm -> Linear -> ReLU -> two
pre-LayerNorm residual MLP blocks -> LayerNorm -> Linear to D. `kind=mlp4` is the paper's wording, a
4-layer MLP (Linear -> ReLU, three times, then Linear to D). Both have hidden width `hidden` (default d).
"""

from __future__ import annotations

import torch
from torch import nn

from vista_exp.models.positions import position_ids

HEAD_KINDS = ("residual", "mlp4")


class ResidualBlock(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.norm, self.fc, self.act = nn.LayerNorm(width), nn.Linear(width, width), nn.ReLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.act(self.fc(self.norm(x)))


class OFTActionHead(nn.Module):
    def __init__(self, latent_dim: int, action_dim: int, hidden: int | None = None, kind: str = "residual"):
        super().__init__()
        if kind not in HEAD_KINDS:
            raise ValueError(f"head.mlp must be one of {HEAD_KINDS}, not {kind!r}")
        hidden = int(hidden or latent_dim)
        self.action_dim = action_dim
        width = latent_dim * action_dim
        if kind == "residual":
            self.net = nn.Sequential(
                nn.LayerNorm(width),
                nn.Linear(width, hidden),
                nn.ReLU(),
                ResidualBlock(hidden),
                ResidualBlock(hidden),
                nn.LayerNorm(hidden),
                nn.Linear(hidden, action_dim),
            )
        else:
            self.net = nn.Sequential(
                nn.Linear(width, hidden),
                nn.ReLU(),
                nn.Linear(hidden, hidden),
                nn.ReLU(),
                nn.Linear(hidden, hidden),
                nn.ReLU(),
                nn.Linear(hidden, action_dim),
            )

    def forward(self, latents: torch.Tensor) -> torch.Tensor:
        """latents [B, H*D, d] -> normalized actions [B, H, D]."""
        b, m, d = latents.shape
        return self.net(latents.reshape(b, m // self.action_dim, self.action_dim * d))


class ActionHead:
    """How a VLA turns its M = H*D action positions into actions: where the latents [B, M, d] are read, the SFT
    loss, and the prediction [B, H, D] (normalized). A head is named by its config's `_target_` (conf/head/) and
    built by `from_config`; it holds no tensors itself: the VLA keeps the head's parameters (`action_head`,
    `placeholder`), so that a checkpoint's tensor names do not depend on the head's code."""

    name = ""  # the config's head name (reports, stages' `heads`)
    tokens = True  # whether its actions are the LM's action tokens (VC, token accuracy, DPO's likelihoods read them)
    unused: tuple[str, ...] = ()  # backbone module-name prefixes that never run with it (no LoRA, no gradient)

    @classmethod
    def from_config(cls, cfg) -> ActionHead:
        raise NotImplementedError

    def install(self, vla) -> None:
        """Add this head's parameters to `vla` (removing another head's)."""
        vla.action_head, vla.placeholder = None, None

    def student_step(self, vla, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """(SFT loss, latents [B, M, d]) from one pass over a training batch."""
        raise NotImplementedError

    def latents(self, vla, batch: dict) -> torch.Tensor:
        """[B, M, d] at the action positions of a training batch."""
        raise NotImplementedError

    def predict_normalized(self, vla, batch: dict, generator: torch.Generator | None) -> torch.Tensor:
        """Action chunk [B, H, D] in normalized units from a prompt-only batch."""
        raise NotImplementedError


class DiscreteHead(ActionHead):
    """OpenVLA's head: actions are the last n_bins tokens of the vocabulary; cross-entropy over the M action
    tokens and the stop token; autoregressive decoding with the KV cache."""

    name = "discrete"

    @classmethod
    def from_config(cls, cfg) -> DiscreteHead:
        return cls()

    def student_step(self, vla, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        out = vla.forward_actions(batch)
        return vla.sft_loss(out), out.hidden[:, : vla.n_action_tokens]

    def latents(self, vla, batch: dict) -> torch.Tensor:
        return vla.discrete_latents(batch)

    def predict_normalized(self, vla, batch: dict, generator: torch.Generator | None) -> torch.Tensor:
        return vla.tokens_to_actions(vla.predict_tokens(batch, generator), normalized=True)


PLACEHOLDERS = ("zero", "learned")
OFT_ATTENTION = ("openvla_oft", "causal_prefix")


class OFTHead(ActionHead):
    """OpenVLA-OFT's head: the M action positions hold placeholders (zero input embeddings, or one learned
    embedding), one forward pass gives the M latents, and OFTActionHead regresses them (L1 on normalized
    actions). Two attention layouts (`attention`), each a float additive 4D mask:
      - openvla_oft (OpenVLA-OFT's own code): [prefix, M placeholders, stop token], every position attends to
        every other in both directions, and the latents are read at the position before each placeholder (the
        last prompt token and the first M-1 placeholders), where a causal LM would predict the action token;
      - causal_prefix: [prefix, M placeholders], the prefix stays causal, the action block sees the prefix and
        itself in both directions, and the latents are read at the placeholders."""

    name = "oft"
    tokens = False
    unused = ("lm_head.",)  # it reads hidden states: the LM's vocabulary projection never runs

    def __init__(self, placeholder: str = "zero", mlp: str = "residual", hidden: int | None = None, attention: str = "openvla_oft"):
        if placeholder not in PLACEHOLDERS:
            raise ValueError(f"head.placeholder must be one of {PLACEHOLDERS}, not {placeholder!r}")
        if attention not in OFT_ATTENTION:
            raise ValueError(f"head.attention must be one of {OFT_ATTENTION}, not {attention!r}")
        if mlp not in HEAD_KINDS:
            raise ValueError(f"head.mlp must be one of {HEAD_KINDS}, not {mlp!r}")
        self.placeholder, self.mlp, self.hidden, self.attention = placeholder, mlp, hidden, attention

    @classmethod
    def from_config(cls, cfg) -> OFTHead:
        return cls(str(cfg.placeholder), str(cfg.mlp), cfg.get("hidden"), str(cfg.attention))

    def install(self, vla) -> None:
        d = vla.llava.config.text_config.hidden_size
        device = next(vla.backbone.parameters()).device
        vla.action_head = OFTActionHead(d, vla.action_dim, self.hidden, self.mlp).to(device)
        vla.placeholder = torch.nn.Parameter(torch.zeros(d, device=device)) if self.placeholder == "learned" else None

    @property
    def trailing(self) -> int:
        """Tokens after the M placeholders: OpenVLA-OFT keeps the stop token there (it is in every training
        sequence, and with bidirectional attention every position sees it)."""
        return 1 if self.attention == "openvla_oft" else 0

    def mask(self, vla, attention_mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
        """[B, L] padding mask of [prefix, M placeholders, trailing] -> float additive [B, 1, L, L]: all
        non-padded positions in both directions (openvla_oft), or a causal prefix with a bidirectional action
        block that sees the whole prefix (causal_prefix)."""
        b, length = attention_mask.shape
        q = torch.arange(length, device=attention_mask.device)
        if self.attention == "openvla_oft":
            allowed = torch.ones(length, length, dtype=torch.bool, device=q.device)
        else:
            action = q >= length - vla.n_action_tokens
            allowed = (q[None, :] <= q[:, None]) | (action[:, None] & action[None, :])
        allowed = allowed[None] & attention_mask.bool()[:, None, :]
        allowed |= torch.eye(length, dtype=torch.bool, device=q.device)[None]  # padded rows see themselves
        mask = torch.zeros(b, 1, length, length, dtype=dtype, device=q.device)
        return mask.masked_fill_(~allowed[:, None], torch.finfo(dtype).min)

    def hidden_states(self, vla, input_ids: torch.Tensor, attention_mask: torch.Tensor, pixel_values: torch.Tensor) -> torch.Tensor:
        """One pass over input_ids [B, L] = [prefix, M placeholders, `trailing` tokens] -> hidden [B, L, d]
        (the placeholders' ids are not read: their input embeddings are zero or the learned vector)."""
        core = vla.llava.model
        embeds = core.get_input_embeddings()(input_ids)
        image = vla.image_features(pixel_values)
        feats = torch.cat(list(image.pooler_output), 0).to(embeds.dtype)
        embeds = embeds.masked_scatter((input_ids == vla.llava.config.image_token_id)[..., None], feats)
        m, end = vla.n_action_tokens, embeds.shape[1] - self.trailing
        span = embeds[:, end - m : end]
        fill = torch.zeros_like(span) if vla.placeholder is None else vla.placeholder.expand_as(span)
        embeds = torch.cat([embeds[:, : end - m], fill, embeds[:, end:]], 1)
        out = core.language_model(
            inputs_embeds=embeds, attention_mask=self.mask(vla, attention_mask, embeds.dtype), position_ids=position_ids(attention_mask)
        )
        return out.last_hidden_state

    def read(self, vla, hidden: torch.Tensor) -> torch.Tensor:
        """hidden [B, L, d] of hidden_states -> the M latents [B, M, d]: at the position before each placeholder
        (openvla_oft), or at the placeholders (causal_prefix)."""
        m, end = vla.n_action_tokens, hidden.shape[1] - self.trailing
        shift = 1 if self.attention == "openvla_oft" else 0
        return hidden[:, end - m - shift : end - shift]

    def latents(self, vla, batch: dict) -> torch.Tensor:
        """[B, M, d] from a training batch [prefix, M action tokens, stop]: the action tokens become placeholders
        (their ids are not read), the stop token stays only where the layout keeps it."""
        cut = batch["input_ids"].shape[1] - 1 + self.trailing
        ids, mask = batch["input_ids"][:, :cut], batch["attention_mask"][:, :cut]
        return self.read(vla, self.hidden_states(vla, ids, mask, batch["pixel_values"]))

    @staticmethod
    def loss(vla, latents: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """L1 between the head's output on latents [B, M, d] and normalized actions [B, H, D]."""
        return (vla.action_head(latents) - actions).abs().mean()

    def student_step(self, vla, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        latents = self.latents(vla, batch)
        return self.loss(vla, latents, batch["actions"]), latents

    def predict_normalized(self, vla, batch: dict, generator: torch.Generator | None) -> torch.Tensor:
        """One forward pass over [prompt, M placeholders, trailing]."""
        ids, mask = batch["input_ids"], batch["attention_mask"]
        b, m = ids.shape[0], vla.n_action_tokens
        tail = [ids.new_full((b, m), vla.tokenizer.pad_id)]  # placeholder ids are never read
        if self.trailing:
            tail.append(ids.new_full((b, 1), vla.tokenizer.eos_id))
        ids = torch.cat([ids, *tail], 1)
        mask = torch.cat([mask, mask.new_ones(b, m + self.trailing)], 1)
        latents = self.read(vla, self.hidden_states(vla, ids, mask, batch["pixel_values"]))
        return vla.action_head(latents).clamp(-1, 1)


def build_head(cfg) -> ActionHead:
    """The head a config names (head._target_: an ActionHead subclass)."""
    from vista_exp.plugins import located, subclass_of

    target = cfg.get("_target_")
    head = located(target, "head._target_", "an ActionHead subclass", "vista_exp.models.heads.OFTHead", subclass_of(ActionHead))
    return head.from_config(cfg)
