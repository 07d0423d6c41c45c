"""The discrete head's one-token decode step, compiled, on a key/value cache sized once (`eval.compile`).

VLA.decode's reference loop calls transformers' language model once per action token: it grows a DynamicCache
by concatenation, rebuilds the attention mask and walks the model's wrappers for every token. CompiledDecoder
runs the same Llama decoder layers (their own modules: norms, projections, MLP, rotary embedding; OneTokenStep)
on one token against preallocated key/value tensors [R, H_kv, C, hd]:
  - on the CPU the step is exported (torch.export) and compiled ahead of time by AOTInductor into a shared
    library with a C++ wrapper, so that a call evaluates no guards and runs no Python per kernel: at batch 1
    that is a third of the step's time, which Dynamo's torch.compile spends around the same kernels;
  - the batch R is padded up to a power of two and the cache length C, rounded up to a multiple of 64, is a
    dynamic dimension, so each batch size is compiled once per process whatever the prompt length;
  - step t attends to the cache's slots 0..t only, with a boolean mask [R, 1, 1, t + 1] (the prompt's left
    padding is masked); that length is a dynamic dimension too, so the one library serves every step while the
    reads of the cache, which bound attention's time, grow with the sequence instead of always covering C
    (on CUDA, where a graph is recorded per shape, every step reads all C slots);
  - the prompt and image pass (prefill) stays transformers' own; its keys and values are copied into the cache.

On the CPU the inductor generates C++ and needs a C compiler (gcc). With freezing and max-autotune it picks, per
matrix product, between MKL and its own small-GEMM kernels, which win for this model's matrix-vector products
(benchmarks/decode_speed.py). Freezing folds the weights into the compiled code, so a decoder is only built for
a policy whose weights no longer change (evaluation: VLA.compile_decoding). On CUDA the step is compiled by
torch.compile and captured as a CUDA graph (mode="reduce-overhead"), the cache tensors at static addresses.

The compiled kernels sum in another order than MKL, so a near-tie between the two best logits can pick the
other token: on tests/test_decoding.py's 216 prompts all greedy tokens equal the reference loop's on a quiet
machine, and one chunk differed (a logit gap of 4.8e-7) where max-autotune timed its kernels on a busy one.
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import torch
from torch._inductor import aoti_compile_and_package, aoti_load_package
from torch._inductor import config as inductor_config

from vista_exp.errors import VistaError

CACHE_BLOCK = 64  # cache lengths are rounded up to a multiple of this
# `auto` compiles where benchmarks/decode_speed.py and eval_throughput.py show a gain net of the compilation
# (10-35 s per batch size on 2 cores): an evaluation that queries one observation at a time (eval.num_envs <= 1,
# a chain evaluation), where a chunk decodes 4-5x faster, and that decodes at least AUTO_MIN_CHUNKS chunks. At
# batch 16 a chunk decodes 2.4-2.6x faster, and the five batch sizes of a vectorised evaluation take about
# 2 minutes to compile, which several hundred Meta-World episodes pay back (eval_throughput.py).
AUTO_MAX_BATCH = 1
AUTO_MIN_CHUNKS = 1000
# nor for a policy of more weights than this: it spends longer reading them for each token (1 GiB at ~50 GB/s,
# 20 ms) than the ~1 ms of overhead per token that compiling removes, and the library would hold a second copy
AUTO_MAX_WEIGHT_BYTES = 1 << 30


def c_compiler() -> str | None:
    """The C compiler the CPU inductor would call, if any."""
    return shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")


def llama_layers(lm) -> bool:
    """Whether the language model's decoder layers have the Llama structure the step runs."""
    needed = ("input_layernorm", "post_attention_layernorm", "self_attn", "mlp")
    layers = getattr(lm, "layers", None)
    return bool(layers) and hasattr(lm, "rotary_emb") and hasattr(lm, "norm") and all(hasattr(layer, n) for layer in layers for n in needed)


def wanted(setting, device: torch.device, planned_chunks: int, max_batch: int, weight_bytes: int = 0) -> bool:
    """eval.compile (auto, true or false; YAML may give a bool) -> whether to compile: as said, or with `auto` on
    the CPU with a C compiler for an evaluation of at least AUTO_MIN_CHUNKS chunks queried at most AUTO_MAX_BATCH
    at a time, by a policy of at most AUTO_MAX_WEIGHT_BYTES (CUDA graphs are not measured by the benchmarks:
    `true` turns them on)."""
    setting = str(setting).lower()
    if setting == "true" and device.type == "cpu" and c_compiler() is None:
        raise VistaError(
            "eval.compile=true on the CPU, but no C compiler (gcc, cc or clang) is on PATH: AOTInductor builds the decode step with one",
            "install gcc (e.g. apt-get install gcc), or pass eval.compile=auto (compiles only where it can) or eval.compile=false",
        )
    if setting in ("true", "false"):
        return setting == "true"
    measured = device.type == "cpu" and c_compiler() is not None and weight_bytes <= AUTO_MAX_WEIGHT_BYTES
    return measured and max_batch <= AUTO_MAX_BATCH and planned_chunks >= AUTO_MIN_CHUNKS


def compile_for_evaluation(policy, setting, planned_chunks: int, max_batch: int, record_vc: bool) -> None:
    """eval.compile: decode with the compiled step where it is wanted and the policy can, compiling before the first
    episode every batch size a query can have (a VC-recording query decodes each measured observation twice more)."""
    import time

    if not hasattr(policy, "compile_decoding"):  # the scripted expert decodes nothing
        return
    weight_bytes = sum(p.numel() * p.element_size() for p in policy.parameters())
    if wanted(setting, next(policy.parameters()).device, planned_chunks, max_batch, weight_bytes) and policy.compile_decoding():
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


def drop_build(package: str) -> None:
    """Remove an AOTInductor package's build folder from inductor's disk cache once the package is loaded: the
    library in it holds the frozen weights (a 7B model's 28 GB), and every policy and batch size would leave one."""
    from torch._inductor.runtime.cache_dir_utils import cache_dir

    with zipfile.ZipFile(package) as archive:
        libraries = [Path(name).name for name in archive.namelist() if name.endswith(".wrapper.so")]
    for library in libraries:
        for built in Path(cache_dir()).glob(f"*/{library}"):
            shutil.rmtree(built.parent, ignore_errors=True)


class OneTokenStep(torch.nn.Module):
    """The language model's Llama decoder layers on one token per row, against key/value caches sized once.

    lm: the Llama language model (LlamaModel); embed, lm_head: its input embedding and vocabulary projection.
    A module of its own, so that torch.export traces the step with the weights as its parameters."""

    def __init__(self, lm, embed, lm_head):
        super().__init__()
        self.lm, self.embed, self.lm_head = lm, embed, lm_head

    def forward(self, tokens, slot, cos, sin, visible, *caches: torch.Tensor) -> torch.Tensor:
        """tokens [R] at cache slot `slot` ([1]) -> logits [R, V]; writes the slot's keys and values.

        cos, sin [R, 1, hd]: the rotary embedding at each row's position; visible [R, 1, 1, T]: which of the
        slots 0..T-1 each row attends to (its unpadded prompt and the tokens decoded so far, this one included).
        T = slot + 1 on the CPU, where the slots past `slot` hold nothing yet and are not read; T = C on CUDA.
        caches: the layers' keys, then their values, each [R, H_kv, C, hd]."""
        from transformers.models.llama.modeling_llama import apply_rotary_pos_emb

        n = len(self.lm.layers)
        keys, values = caches[:n], caches[n:]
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


# inductor's options that keep the autotuned kernels' timing tables and stats lines off the terminal
QUIET = {"autotune_num_choices_displayed": 0, "max_autotune_report_choices_stats": False}


class CompiledDecoder:
    """Greedy or sampled decoding of M tokens after a prefill, one compiled step per token.

    lm: the Llama language model (LlamaModel); embed, lm_head: its input embedding and vocabulary projection."""

    def __init__(self, lm, embed, lm_head, device: torch.device, autotune: bool = True):
        if not llama_layers(lm):
            raise ValueError(f"the compiled decode step runs Llama decoder layers, not {type(lm).__name__}'s")
        self.lm = lm
        self.module = OneTokenStep(lm, embed, lm_head)
        self.autotune = autotune
        self.caches: dict[int, list[torch.Tensor]] = {}  # batch size -> its layers' keys, then values
        self.steps: dict[int, Callable] = {}  # batch size -> its step compiled ahead of time (CPU)
        self.cuda = device.type == "cuda"
        if self.cuda:
            # every batch size is its own CUDA graph; an evaluation meets a handful of them
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
            self.cuda_step = torch.compile(self.module, dynamic=False, fullgraph=True, mode="reduce-overhead")

    def cache(self, rows: int, length: int, like: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Key and value tensors [rows, H_kv, length, hd] per layer, kept for the next call of the same shape
        (one per batch size: a new length replaces it, so that a 7B model's caches never pile up)."""
        kept = self.caches.get(rows)
        if kept is None or kept[0].shape[2] != length:
            _, heads, _, dim = like.shape
            n = len(self.lm.layers)
            kept = [like.new_zeros(rows, heads, length, dim) for _ in range(2 * n)]
            if self.cuda:
                for t in kept:
                    torch._dynamo.mark_dynamic(t, 2)  # one graph per batch size, whatever the cache length
                    torch._dynamo.mark_static_address(t)
            self.caches[rows] = kept
        n = len(kept) // 2
        return kept[:n], kept[n:]

    def cpu_step(self, args: tuple[torch.Tensor, ...]) -> Callable:
        """The step for args' batch size, compiled on its first call by AOTInductor into a shared library whose
        C++ wrapper runs the kernels: a call costs no guard evaluation and no Python per kernel, a third of the
        one-token step at batch 1 (benchmarks/decode_speed.py). The cache length C and the attended length T
        are dynamic dimensions, so one library serves every prompt length and every step. Its inputs must be
        contiguous: the library assumes the strides it was compiled for and does not check them."""
        step = self.steps.get(args[0].shape[0])
        if step is None:
            length, seen = torch.export.Dim("cache_length", min=2), torch.export.Dim("attended", min=2)
            shapes = ({}, {}, {}, {}, {3: seen}, tuple({2: length} for _ in args[5:]))
            program = torch.export.export(self.module, args, dynamic_shapes=shapes)
            # max-autotune times MKL against the inductor's own GEMM kernels for every product (compiles longer);
            # concat_linear makes the q/k/v and the gate/up products of one input one product each (frozen weights
            # concatenated): fewer, larger products, a chunk 6-9% faster (benchmarks/decode_speed.py)
            options = {"freezing": True, "max_autotune": self.autotune, "cpp.enable_concat_linear": True, **QUIET}
            with tempfile.TemporaryDirectory(prefix="vista-decode-") as folder:
                package = aoti_compile_and_package(program, package_path=f"{folder}/step.pt2", inductor_configs=options)
                loaded = aoti_load_package(package)
                drop_build(package)
            # the loader's own run, without the per-call parsing of the call spec in the loaded model's __call__
            run = loaded.loader.boxed_run
            step = self.steps[args[0].shape[0]] = lambda *inputs: run(list(inputs))[0]
        return step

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
        # step reads no slot past t); built once for all steps
        visible = prompt[None] | ((slots >= length) & (slots <= written[:, None]))[:, None]  # [M-1, R, C]
        positions = torch.zeros(padded, n_tokens - 1, dtype=last_pos.dtype, device=mask.device)
        positions[:rows] = last_pos + torch.arange(1, n_tokens, device=mask.device)
        cos, sin = self.lm.rotary_emb(keys[0], positions)  # [R, M-1, hd]
        cos, sin = cos.transpose(0, 1).contiguous(), sin.transpose(0, 1).contiguous()  # [M-1, R, hd]: a step's is contiguous
        tokens = [first]
        step_in = first.new_zeros(padded)
        for i in range(n_tokens - 1):
            step_in[:rows] = tokens[-1]
            args = (step_in, written[i : i + 1], cos[i, :, None], sin[i, :, None])
            if self.cuda:  # a CUDA graph is recorded per shape: there every step reads all C slots, the unwritten ones masked
                with inductor_config.patch(**QUIET):
                    logits = self.cuda_step(step_in.clone(), *args[1:], visible[i, :, None, None], *keys, *values)
            else:
                args = (*args, visible[i, :, None, None, : length + i + 1].contiguous(), *keys, *values)
                logits = self.cpu_step(args)(*args)
            tokens.append(pick(logits[:rows]))
        return torch.stack(tokens, 1)
