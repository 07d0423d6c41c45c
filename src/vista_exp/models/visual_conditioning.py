"""Visual conditioning (paper section 3.2): how far the action-token distribution moves when the image is
destroyed by forward diffusion.

    VC_tau = KL( pi(. | o, g, a_<tau) || pi(. | o', g, a_<tau) ),  tau = 1..M  (M = H*D)

o' is o after K = 999 steps of forward diffusion with a linear beta schedule 1e-5 .. 5e-3 (VCD's noise),
applied in closed form, o' = sqrt(abar) o + sqrt(1 - abar) eps, to the model-normalized pixel tensor. The
prefix a_<tau is sampled from the clean-image policy over its action bins (seeded; greedy as an option). Both
distributions come from one batched teacher-forced pass over [prompt, a_1 .. a_M] (the clean and the noised
image side by side), with logits only at the M positions: never one pass per position. `support="action_bins"`
renormalizes both over the 256 bin tokens.

In rollouts (`chunks_and_vc`, behind VLA.act_and_measure) the measurement rides along the chunks' own decoding loop instead: each measured
observation decodes twice more, with the clean image (drawing the prefix) and with the noised one (fed the same
draws), so the two distributions at step tau are read from that loop's logits and no teacher-forced pass runs.

The functions take the VLA and use only its public interface (hidden_states, llava.lm_head, predict_tokens,
decode, next_token); the metric and the training callback that log it are in stages/visual_conditioning.py.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from vista_exp.errors import VistaError
from vista_exp.models.draws import per_row

SUPPORTS = ("full", "action_bins")


def alpha_bar(steps: int = 999, beta_start: float = 1e-5, beta_end: float = 5e-3) -> float:
    """prod_k (1 - beta_k) of the linear schedule."""
    betas = torch.linspace(beta_start, beta_end, steps, dtype=torch.float64)
    return float(torch.prod(1 - betas))


def diffusion_noise(
    pixels: torch.Tensor, steps: int = 999, beta_start: float = 1e-5, beta_end: float = 5e-3, generator: torch.Generator | None = None
) -> torch.Tensor:
    """pixels [B, 3, S, S] (model-normalized) after `steps` of forward diffusion, in closed form."""
    abar = alpha_bar(steps, beta_start, beta_end)
    eps = per_row(torch.randn, pixels.shape, generator, pixels.device, pixels.dtype)  # a list: one generator per row
    return abar**0.5 * pixels + (1 - abar) ** 0.5 * eps


def check_measurable(vla) -> None:
    if not vla.head.tokens:
        raise VistaError(
            "visual conditioning compares action-token distributions, and an OFT policy has none",
            "measure the discrete policies (Stages 0-2 of VISTA, OpenVLA-8step)",
        )


def _log_probs(vla, logits: torch.Tensor, support: str) -> torch.Tensor:
    if support == "action_bins":
        # the bins only: a padded embedding (OpenVLA's 32064 rows) has rows past the last bin (32000..32063)
        logits = logits[..., vla.action_tokenizer.first_id : vla.action_tokenizer.vocab_size]
    return torch.log_softmax(logits.float(), dim=-1)


def token_kl(vla, clean_logits: torch.Tensor, noisy_logits: torch.Tensor, support: str) -> torch.Tensor:
    """KL(p_clean || p_noisy) over the last dimension: logits [..., V] -> [...]."""
    clean_lp, noisy_lp = _log_probs(vla, clean_logits, support), _log_probs(vla, noisy_logits, support)
    return F.kl_div(noisy_lp, clean_lp, log_target=True, reduction="none").sum(-1).clamp(min=0)


def teacher_forced_logits(vla, prompt: dict, tokens: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """One pass over [prompt, tokens [B, M]] -> logits [B, M, V] predicting each token from its prefix."""
    m = tokens.shape[1]
    batch = {
        "input_ids": torch.cat([prompt["input_ids"], tokens], 1),
        "attention_mask": torch.cat([prompt["attention_mask"], prompt["attention_mask"].new_ones(tokens.shape)], 1),
        "pixel_values": pixels,
    }
    hidden = vla.hidden_states(batch)
    return vla.llava.lm_head(hidden[:, -(m + 1) : -1])


def sample_prefix(vla, prompt: dict, generator: torch.Generator | None, greedy: bool) -> torch.Tensor:
    """[B, M] action tokens decoded from the clean image: sampled at temperature 1 (seeded) or greedy.

    Drawn over the 256 action bins, the tokens an action chunk is made of: a draw from the whole vocabulary
    can land on a prompt or image token, which is no action and cannot be teacher-forced after an image."""
    saved = vla.temperature, vla.decode_support
    vla.temperature, vla.decode_support = (0.0 if greedy else 1.0), "action_bins"
    try:
        return vla.predict_tokens(prompt, generator)
    finally:
        vla.temperature, vla.decode_support = saved


@torch.no_grad()
def visual_conditioning(
    vla,
    prompt: dict,
    generator: torch.Generator | None = None,
    greedy: bool = False,
    support: str = "full",
    steps: int = 999,
    tokens: torch.Tensor | None = None,
    noisy: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per-token KL(p_clean || p_noisy) [B, M] for a prompt-only batch (input_ids, attention_mask, pixel_values).
    tokens [B, M] / noisy [B, 3, S, S]: a given prefix / noised image instead of drawing them (prefix first)."""
    check_measurable(vla)
    if support not in SUPPORTS:
        raise VistaError(f"visual conditioning support={support!r} is not an option", "use support=full or support=action_bins")
    pixels = prompt["pixel_values"]
    if tokens is None:
        tokens = sample_prefix(vla, prompt, generator, greedy)
    if noisy is None:
        noisy = diffusion_noise(pixels, steps=steps, generator=generator)
    # the clean and the noised image in one batched pass (identical rows compute identically: a blind model scores 0)
    both = {k: torch.cat([v, v]) for k, v in prompt.items() if k != "pixel_values"}
    logits = teacher_forced_logits(vla, both, torch.cat([tokens, tokens]), torch.cat([pixels, noisy]))
    clean, noised = logits.chunk(2)
    return token_kl(vla, clean, noised, support)


@torch.no_grad()
def chunks_and_vc(
    vla, batch: dict, rows: list[int], generators: list, support: str = "full", steps: int = 999
) -> tuple[torch.Tensor, torch.Tensor]:
    """The greedy action tokens [B, M] of a prompt-only batch and the VC [len(rows), M] of its rows `rows`, from one
    decoding loop over B + 2 len(rows) sequences (one seeded generator per measured row).

    A measured row decodes as a clean twin, drawing its prefix at temperature 1 over the action bins, and a noised
    twin fed the same draws; their logits at step tau are p(. | o, g, a_<tau) and p(. | o', g, a_<tau). The prompts'
    pass runs once for the B observations and once for the noised images. Each row's generator draws its noise
    first, then its prefix (visual_conditioning draws them the other way round: the same distribution, other draws)."""
    check_measurable(vla)
    ids, mask, pixels = batch["input_ids"], batch["attention_mask"], batch["pixel_values"]
    b, r = ids.shape[0], len(rows)
    picked = torch.as_tensor(rows, dtype=torch.long, device=ids.device)
    noisy = diffusion_noise(pixels[picked], steps=steps, generator=list(generators))
    prefill = {
        "input_ids": torch.cat([ids, ids[picked]]),
        "attention_mask": torch.cat([mask, mask[picked]]),
        "pixel_values": torch.cat([pixels, noisy]),
    }
    # sequences: the B greedy chunks | the clean twins (prompt rows[i]) | the noised twins (prompt B + i)
    order = torch.cat([torch.arange(b, device=ids.device), picked, torch.arange(b, b + r, device=ids.device)])
    kls = []

    def pick(logits: torch.Tensor) -> torch.Tensor:
        clean, noised = logits[b : b + r], logits[b + r :]
        kls.append(token_kl(vla, clean, noised, support))
        drawn = vla.next_token(clean, list(generators), temperature=1.0, support="action_bins")
        return torch.cat([vla.next_token(logits[:b], None), drawn, drawn])

    tokens = vla.decode(prefill, pick, order)
    return tokens[:b], torch.stack(kls, 1)


@torch.no_grad()
def visual_conditioning_stepwise(
    vla, prompt: dict, tokens: torch.Tensor, noisy_pixels: torch.Tensor, support: str = "full"
) -> torch.Tensor:
    """The naive reference: one clean and one noisy forward pass per position tau. [B, M]."""
    out = []
    for tau in range(tokens.shape[1]):
        ids = torch.cat([prompt["input_ids"], tokens[:, :tau]], 1)
        mask = torch.cat([prompt["attention_mask"], prompt["attention_mask"].new_ones(tokens[:, :tau].shape)], 1)
        logits = [
            vla.llava.lm_head(vla.hidden_states({"input_ids": ids, "attention_mask": mask, "pixel_values": pixels})[:, -1])
            for pixels in (prompt["pixel_values"], noisy_pixels)
        ]
        out.append(token_kl(vla, *logits, support))
    return torch.stack(out, 1)
