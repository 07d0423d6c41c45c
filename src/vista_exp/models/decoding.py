"""The discrete head's one-token decode step, compiled, on a key/value cache sized once (`eval.compile`).

VLA.decode's reference loop calls transformers' language model once per action token: it grows a DynamicCache
by concatenation, rebuilds the attention mask and walks the model's wrappers for every token. CompiledDecoder
runs the same Llama decoder layers (their own modules: norms, projections, MLP, rotary embedding) on one token
against preallocated key/value tensors [R, H_kv, C, hd], compiled by torch.compile:
  - the batch R is padded up to a power of two and the cache length C, rounded up to a multiple of 64, is a
    dynamic dimension, so each batch size is compiled once per process whatever the prompt length (a later
    process reads the products' autotuning from inductor's disk cache, 40 -> 20 s, but compiles the frozen graph
    again: its MKL-DNN-packed weights cannot be stored there);
  - step t attends to the cache's slots 0..t only, with a boolean mask [R, 1, 1, t + 1] (the prompt's left
    padding is masked); that length is a dynamic dimension too, so the one graph serves every step while the
    reads of the cache, which bound attention's time, grow with the sequence instead of always covering C
    (1.1x per chunk at batch 16; on CUDA, where a graph is recorded per shape, every step reads all C slots);
  - the prompt and image pass (prefill) stays transformers' own; its keys and values are copied into the cache.

On the CPU the inductor generates C++ and needs a C compiler (gcc). With freezing and max-autotune it picks, per
matrix product, between MKL and its own small-GEMM kernels, which win for this model's matrix-vector products
(benchmarks/decode_speed.py). Freezing folds the weights into the compiled code, so a decoder is only built for
a policy whose weights no longer change (evaluation: VLA.compile_decoding). On CUDA the step is captured as a
CUDA graph (mode="reduce-overhead"), the cache tensors at static addresses.

The greedy tokens equal the reference loop's on the prompts of tests/test_decoding.py; the compiled kernels
sum in another order than MKL, so a near-tie between two logits could in principle pick the other token.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable

import torch
from torch._inductor import config as inductor_config

CACHE_BLOCK = 64  # cache lengths are rounded up to a multiple of this
# `auto` compiles where benchmarks/decode_speed.py and eval_throughput.py show a gain net of the compilation
# (10-40 s per batch size on 2 cores): an evaluation that queries one observation at a time (eval.num_envs <= 1,
# a chain evaluation), where a chunk decodes 3-4x faster, and that decodes at least AUTO_MIN_CHUNKS chunks. At
# batch 16 a chunk decodes only 2.1-2.6x faster (median 2.3), and the five batch sizes of a vectorised evaluation
# take minutes to compile, more than a few thousand chunks save.
AUTO_MAX_BATCH = 1
AUTO_MIN_CHUNKS = 1000


def c_compiler() -> str | None:
    """The C compiler the CPU inductor would call, if any."""
    return shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")


def llama_layers(lm) -> bool:
    """Whether the language model's decoder layers have the Llama structure the step runs."""
    needed = ("input_layernorm", "post_attention_layernorm", "self_attn", "mlp")
    layers = getattr(lm, "layers", None)
    return bool(layers) and hasattr(lm, "rotary_emb") and hasattr(lm, "norm") and all(hasattr(layer, n) for layer in layers for n in needed)


def wanted(setting, device: torch.device, planned_chunks: int, max_batch: int) -> bool:
    """eval.compile (auto, true or false; YAML may give a bool) -> whether to compile: as said, or with `auto` on
    the CPU with a C compiler for an evaluation of at least AUTO_MIN_CHUNKS chunks queried at most AUTO_MAX_BATCH
    at a time (CUDA graphs are not measured by the benchmarks: `true` turns them on)."""
    setting = str(setting).lower()
    if setting in ("true", "false"):
        return setting == "true"
    return device.type == "cpu" and c_compiler() is not None and max_batch <= AUTO_MAX_BATCH and planned_chunks >= AUTO_MIN_CHUNKS


def compile_for_evaluation(policy, setting, planned_chunks: int, max_batch: int, record_vc: bool) -> None:
    """eval.compile: decode with the compiled step where it is wanted and the policy can, compiling before the first
    episode every batch size a query can have (a VC-recording query decodes each measured observation twice more)."""
    import time

    if not hasattr(policy, "compile_decoding"):  # the scripted expert decodes nothing
        return
    if wanted(setting, next(policy.parameters()).device, planned_chunks, max_batch) and policy.compile_decoding():
        rows = max_batch * (3 if record_vc else 1)
        print(f"decoding: compiling the one-token step for batches up to {rows} (eval.compile={setting}) ...", flush=True)
        start = time.monotonic()
        policy.warm_decoding(rows)
        print(f"decoding: compiled in {time.monotonic() - start:.0f} s", flush=True)


def padded_batch(rows: int) -> int:
    return 1 << max(rows - 1, 0).bit_length()


def padded_length(length: int) -> int:
    return -(-length // CACHE_BLOCK) * CACHE_BLOCK


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, visible: torch.Tensor, scale: float) -> torch.Tensor:
    """One query per row: q [R, H, 1, hd], k and v [R, H_kv, C, hd], visible [R, 1, 1, C] -> [R, H, 1, hd].
    Written out rather than SDPA: CPU SDPA's flash kernel costs ~10x the arithmetic for a single query, and
    written out the inductor fuses the mask and the softmax."""
    groups = q.shape[1] // k.shape[1]
    if groups > 1:  # grouped-query attention: each key/value head serves `groups` query heads
        k, v = k.repeat_interleave(groups, 1), v.repeat_interleave(groups, 1)
    scores = (q @ k.transpose(-1, -2)) * scale
    return scores.masked_fill(~visible, float("-inf")).softmax(-1) @ v


class CompiledDecoder:
    """Greedy or sampled decoding of M tokens after a prefill, one compiled step per token.

    lm: the Llama language model (LlamaModel); embed, lm_head: its input embedding and vocabulary projection."""

    def __init__(self, lm, embed, lm_head, device: torch.device, autotune: bool = True):
        if not llama_layers(lm):
            raise ValueError(f"the compiled decode step runs Llama decoder layers, not {type(lm).__name__}'s")
        self.lm, self.embed, self.lm_head = lm, embed, lm_head
        self.caches: dict[int, list[torch.Tensor]] = {}  # batch size -> its layers' keys, then values
        self.cuda = device.type == "cuda"
        # every batch size is its own graph; an evaluation meets a handful of them
        torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
        if self.cuda:
            self.step = torch.compile(self._step, dynamic=False, fullgraph=True, mode="reduce-overhead")
        else:
            # max-autotune times MKL against the inductor's own GEMM kernels for every product (compiles longer)
            mode = "max-autotune" if autotune else None
            self.step = torch.compile(self._step, dynamic=False, fullgraph=True, mode=mode)

    def cache(self, rows: int, length: int, like: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Key and value tensors [rows, H_kv, length, hd] per layer, kept for the next call of the same shape
        (one per batch size: a new length replaces it, so that a 7B model's caches never pile up)."""
        kept = self.caches.get(rows)
        if kept is None or kept[0].shape[2] != length:
            _, heads, _, dim = like.shape
            n = len(self.lm.layers)
            kept = [like.new_zeros(rows, heads, length, dim) for _ in range(2 * n)]
            for t in kept:
                # one graph per batch size, whatever the cache length: only attention's loops depend on it
                torch._dynamo.mark_dynamic(t, 2)
                if self.cuda:
                    torch._dynamo.mark_static_address(t)
            self.caches[rows] = kept
        n = len(kept) // 2
        return kept[:n], kept[n:]

    def _step(
        self,
        tokens: torch.Tensor,
        keys: list[torch.Tensor],
        values: list[torch.Tensor],
        slot: torch.Tensor,
        cos: torch.Tensor,
        sin: torch.Tensor,
        visible: torch.Tensor,
    ) -> torch.Tensor:
        """tokens [R] at cache slot `slot` ([1]) -> logits [R, V]; writes the slot's keys and values.

        cos, sin [R, 1, hd]: the rotary embedding at each row's position; visible [R, 1, 1, T]: which of the
        slots 0..T-1 each row attends to (its unpadded prompt and the tokens decoded so far, this one included).
        T = slot + 1 on the CPU, where the slots past `slot` hold nothing yet and are not read; T = C on CUDA."""
        from transformers.models.llama.modeling_llama import apply_rotary_pos_emb

        rows, seen = tokens.shape[0], visible.shape[-1]
        h = self.embed(tokens[:, None])
        for j, layer in enumerate(self.lm.layers):
            attn = layer.self_attn
            x = layer.input_layernorm(h)
            shape = (rows, 1, -1, attn.head_dim)
            q = attn.q_proj(x).view(shape).transpose(1, 2)
            k = attn.k_proj(x).view(shape).transpose(1, 2)
            v = attn.v_proj(x).view(shape).transpose(1, 2)
            q, k = apply_rotary_pos_emb(q, k, cos, sin)
            keys[j].index_copy_(2, slot, k)
            values[j].index_copy_(2, slot, v)
            o = attention(q, keys[j][:, :, :seen], values[j][:, :, :seen], visible, attn.scaling)
            h = h + attn.o_proj(o.transpose(1, 2).reshape(rows, 1, -1))
            h = h + layer.mlp(layer.post_attention_layernorm(h))
        return self.lm_head(self.lm.norm(h)[:, -1])

    def decode(self, cache, first: torch.Tensor, mask: torch.Tensor, last_pos: torch.Tensor, n_tokens: int, pick: Callable) -> torch.Tensor:
        """After the prefill: `cache` its DynamicCache (keys [R, H_kv, L, hd] per layer), first [R] the token it
        picked, mask [R, L] the prompt's padding, last_pos [R, 1] the last prompt position -> ids [R, n_tokens]."""
        rows, length = mask.shape
        padded, size = padded_batch(rows), padded_length(length + n_tokens - 1)
        keys, values = self.cache(padded, size, cache.layers[0].keys)
        for j, layer in enumerate(cache.layers):
            keys[j][:rows, :, :length] = layer.keys
            values[j][:rows, :, :length] = layer.values
        # padding rows attend to slot 0 only (their outputs are dropped): never a row with nothing to attend to
        prompt = mask.new_zeros(padded, size, dtype=torch.bool)
        prompt[:rows, :length] = mask.bool()
        prompt[rows:, 0] = True
        slots = torch.arange(size, device=mask.device)
        written = torch.arange(length, length + n_tokens - 1, device=mask.device)  # the slot each step writes
        # per step: the prompt and the tokens decoded so far, this one included, over the slots 0..t only (the
        # step reads no slot past t); one tensor for all steps, so the loop only takes views of it
        visible = prompt[None] | ((slots >= length) & (slots <= written[:, None]))[:, None]  # [M-1, R, C]
        positions = torch.zeros(padded, n_tokens - 1, dtype=last_pos.dtype, device=mask.device)
        positions[:rows] = last_pos + torch.arange(1, n_tokens, device=mask.device)
        cos, sin = self.lm.rotary_emb(keys[0], positions)  # [R, M-1, hd]
        tokens = [first]
        step_in = first.new_zeros(padded)
        # read where a shape is compiled (its first call), not from compile()'s options: freezing, and neither the
        # autotuned kernels' timing tables nor their stats lines on the terminal
        quiet = {"autotune_num_choices_displayed": 0, "max_autotune_report_choices_stats": False}
        with inductor_config.patch(freezing=not self.cuda, **quiet):
            for i in range(n_tokens - 1):
                step_in[:rows] = tokens[-1]
                # a CUDA graph is recorded per shape: there every step reads all C slots, the unwritten ones masked
                attended = visible[i, :, None, None, : size if self.cuda else length + i + 1]
                torch._dynamo.mark_dynamic(attended, 3)
                logits = self.step(step_in.clone(), keys, values, written[i : i + 1], cos[:, i : i + 1], sin[:, i : i + 1], attended)
                tokens.append(pick(logits[:rows]))
        return torch.stack(tokens, 1)
