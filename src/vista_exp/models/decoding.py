"""The discrete head's decoding compiled: the prompt pass and the one-token step, on a key/value cache sized once
(`eval.compile`).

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
  - the prefill runs the same layers over the whole prompt (PromptPass), compiled the same way with the prompt
    length a dynamic dimension, and writes its keys and values straight into the cache; the image tokens and
    the text embeddings it starts from are the Llava model's own (VLA.prompt_embeddings). At batch 16 its
    language model takes under half of transformers' time: freezing makes the products oneDNN linears on
    prepacked weights (on AMD CPUs about twice the rate of MKL, which takes an AVX2 path there), and the norms,
    rotary embedding and masked softmax are fused (benchmarks/decode_speed.py).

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
# (the step and the prompt pass, 25-65 s per batch size on 2 cores): an evaluation that queries one observation
# at a time (eval.num_envs <= 1, a chain evaluation), where a chunk decodes 5-6.6x faster (70-150 ms saved, so
# the compilation is paid back within 1000 chunks), and that decodes at least AUTO_MIN_CHUNKS chunks. At batch 16
# a chunk decodes 2.6-3.1x faster, but the five batch sizes of a vectorised evaluation take 3-5 minutes to
# compile, which only a long evaluation pays back: `true` turns it on there.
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
    """n queries per row: q [R, H, n, hd], k and v [R, H_kv, T, hd], visible [R, 1, n, T] -> [R, H, n, hd].
    Written out rather than SDPA: CPU SDPA's flash kernel costs ~10x the arithmetic for a single query (the step's
    n = 1), and written out the inductor fuses the mask and the softmax."""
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


def run_layers(lm, h, slots, cos, sin, visible, keys, values) -> torch.Tensor:
    """The Llama decoder layers of `lm` on h [R, n, D], n tokens per row at cache slots `slots` [n] -> the final
    norm's output [R, n, D]; writes those slots' keys and values.

    cos, sin [R, n, hd]: the rotary embedding at each token's position; visible [R, 1, n, T]: which of the slots
    0..T-1 each token attends to; keys, values: the layers' caches, each [R, H_kv, C, hd], T <= C."""
    from transformers.models.llama.modeling_llama import apply_rotary_pos_emb

    rows, n = h.shape[0], h.shape[1]
    seen = visible.shape[-1]
    for j, layer in enumerate(lm.layers):
        attn = layer.self_attn
        x = layer.input_layernorm(h)
        shape = (rows, n, -1, attn.head_dim)
        q = attn.q_proj(x).view(shape).transpose(1, 2)
        k = attn.k_proj(x).view(shape).transpose(1, 2)
        v = attn.v_proj(x).view(shape).transpose(1, 2)
        q, k = apply_rotary_pos_emb(q, k, cos, sin)
        keys[j].index_copy_(2, slots, k)
        values[j].index_copy_(2, slots, v)
        o = attention(q, keys[j][:, :, :seen], values[j][:, :, :seen], visible, attn.scaling)
        h = h + attn.o_proj(o.transpose(1, 2).reshape(rows, n, -1))
        h = h + layer.mlp(layer.post_attention_layernorm(h))
    return lm.norm(h)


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
        n = len(self.lm.layers)
        h = run_layers(self.lm, self.embed(tokens[:, None]), slot, cos, sin, visible, caches[:n], caches[n:])
        return self.lm_head(h[:, -1])


class PromptPass(torch.nn.Module):
    """The language model's Llama decoder layers on the whole prompt (image tokens included), filling the
    key/value caches' first L slots: the prefill of the compiled decoding. lm: the Llama language model."""

    def __init__(self, lm):
        super().__init__()
        self.lm = lm

    def forward(self, embeds, slots, cos, sin, visible, *caches: torch.Tensor) -> torch.Tensor:
        """embeds [R, L, D] (the text and image embeddings) at slots [L] = 0..L-1 -> the last position's hidden
        state [R, D] (after the final norm: what the LM head reads); writes the slots' keys and values.

        cos, sin [R, L, hd]: the rotary embedding at each position; visible [R, 1, L, L]: causal over the
        unpadded prompt (a left-padding position sees itself only, so that nothing is computed from no input);
        caches: the layers' keys, then their values, each [R, H_kv, C, hd], C >= L."""
        n = len(self.lm.layers)
        return run_layers(self.lm, embeds, slots, cos, sin, visible, caches[:n], caches[n:])[:, -1]


# inductor's options that keep the autotuned kernels' timing tables and stats lines off the terminal
QUIET = {"autotune_num_choices_displayed": 0, "max_autotune_report_choices_stats": False}


class CompiledDecoder:
    """Greedy or sampled decoding of M tokens: the prompt pass, then one compiled step per token.

    lm: the Llama language model (LlamaModel); embed, lm_head: its input embedding and vocabulary projection."""

    def __init__(self, lm, embed, lm_head, device: torch.device, autotune: bool = True):
        if not llama_layers(lm):
            raise ValueError(f"the compiled decode step runs Llama decoder layers, not {type(lm).__name__}'s")
        self.lm = lm
        self.module = OneTokenStep(lm, embed, lm_head)
        self.prompt_module = PromptPass(lm)
        self.autotune = autotune
        self.caches: dict[int, list[torch.Tensor]] = {}  # batch size -> its layers' keys, then values
        self.steps: dict[int, Callable] = {}  # batch size -> its step compiled ahead of time (CPU)
        self.prompt_passes: dict[int, Callable] = {}  # batch size -> its prompt pass compiled ahead of time (CPU)
        self.prompted = 0  # the batch size whose caches hold the last prefill's prompts
        self.cuda = device.type == "cuda"
        if self.cuda:
            # every batch size is its own CUDA graph; an evaluation meets a handful of them
            torch._dynamo.config.recompile_limit = max(torch._dynamo.config.recompile_limit, 64)
            self.cuda_step = torch.compile(self.module, dynamic=False, fullgraph=True, mode="reduce-overhead")

    def cache(self, rows: int, length: int, like: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Key and value tensors [rows, H_kv, length, hd] per layer (like's dtype and device), kept for the next
        call of the same shape (one per batch size: a new length replaces it, so that a 7B model's caches never
        pile up)."""
        kept = self.caches.get(rows)
        if kept is None or kept[0].shape[2] != length:
            config = self.lm.config
            heads = config.num_key_value_heads
            dim = getattr(config, "head_dim", None) or config.hidden_size // config.num_attention_heads
            n = len(self.lm.layers)
            kept = [like.new_zeros(rows, heads, length, dim) for _ in range(2 * n)]
            if self.cuda:
                for t in kept:
                    torch._dynamo.mark_dynamic(t, 2)  # one graph per batch size, whatever the cache length
                    torch._dynamo.mark_static_address(t)
            self.caches[rows] = kept
        n = len(kept) // 2
        return kept[:n], kept[n:]

    def ahead_of_time(self, module: torch.nn.Module, args: tuple[torch.Tensor, ...], shapes: tuple, autotune: bool) -> Callable:
        """module exported (torch.export, `shapes` its dynamic dimensions) and compiled by AOTInductor into a
        shared library whose C++ wrapper runs the kernels: a call costs no guard evaluation and no Python per
        kernel, a third of the one-token step at batch 1 (benchmarks/decode_speed.py). Its inputs must be
        contiguous: the library assumes the strides it was compiled for and does not check them."""
        program = torch.export.export(module, args, dynamic_shapes=shapes)
        # max-autotune times MKL against the inductor's own GEMM kernels for every product (compiles longer);
        # concat_linear makes the q/k/v and the gate/up products of one input one product each (frozen weights
        # concatenated): fewer, larger products, a chunk 6-9% faster (benchmarks/decode_speed.py)
        options = {"freezing": True, "max_autotune": autotune, "cpp.enable_concat_linear": True, **QUIET}
        with tempfile.TemporaryDirectory(prefix="vista-decode-") as folder:
            package = aoti_compile_and_package(program, package_path=f"{folder}/module.pt2", inductor_configs=options)
            loaded = aoti_load_package(package)
            drop_build(package)
        # the loader's own run, without the per-call parsing of the call spec in the loaded model's __call__
        run = loaded.loader.boxed_run
        return lambda *inputs: run(list(inputs))[0]

    def cpu_step(self, args: tuple[torch.Tensor, ...]) -> Callable:
        """The step for args' batch size, compiled on its first call. The cache length C and the attended
        length T are dynamic dimensions, so one library serves every prompt length and every step."""
        step = self.steps.get(args[0].shape[0])
        if step is None:
            length, seen = torch.export.Dim("cache_length", min=2), torch.export.Dim("attended", min=2)
            shapes = ({}, {}, {}, {}, {3: seen}, tuple({2: length} for _ in args[5:]))
            step = self.steps[args[0].shape[0]] = self.ahead_of_time(self.module, args, shapes, self.autotune)
        return step

    def prompt_pass(self, args: tuple[torch.Tensor, ...]) -> Callable:
        """The prompt pass for args' batch size: compiled on its first call on the CPU (the prompt length L and
        the cache length C are dynamic dimensions), the module itself on CUDA."""
        if self.cuda:
            return self.prompt_module
        run = self.prompt_passes.get(args[0].shape[0])
        if run is None:
            length, cache_length = torch.export.Dim("prompt_length", min=2), torch.export.Dim("cache_length", min=2)
            shapes = (
                {1: length},
                {0: length},
                {1: length},
                {1: length},
                {2: length, 3: length},
                tuple({2: cache_length} for _ in args[5:]),
            )
            # without max-autotune: the prompt's products are large enough for oneDNN, and autotuning them lengthens
            # the compilation for no gain (decode_speed.py: the prefill as fast with it as without)
            run = self.prompt_passes[args[0].shape[0]] = self.ahead_of_time(self.prompt_module, args, shapes, autotune=False)
        return run

    def prefill(self, embeds: torch.Tensor, mask: torch.Tensor, positions: torch.Tensor, n_tokens: int) -> torch.Tensor:
        """The prompt pass of embeds [B, L, D] (left-padded; mask [B, L] its padding, positions [B, L]) into the
        caches of the padded batch, sized for n_tokens more -> the last position's hidden state [B, D]."""
        prompts, length = mask.shape
        padded, size = padded_batch(prompts), padded_length(length + n_tokens - 1)
        keys, values = self.cache(padded, size, embeds)
        full = embeds.new_zeros(padded, length, embeds.shape[-1])
        full[:prompts] = embeds
        at = positions.new_zeros(padded, length)
        at[:prompts] = positions
        cos, sin = self.lm.rotary_emb(full, at)  # [R, L, hd]
        unpadded = mask.new_zeros(padded, length, dtype=torch.bool)
        unpadded[:prompts] = mask.bool()
        causal = torch.ones(length, length, dtype=torch.bool, device=mask.device).tril()
        own = torch.eye(length, dtype=torch.bool, device=mask.device)
        visible = ((causal & unpadded[:, None, :]) | own)[:, None]  # [R, 1, L, L]
        slots = torch.arange(length, device=mask.device)
        args = (full, slots, cos.contiguous(), sin.contiguous(), visible, *keys, *values)
        self.prompted = padded  # the batch size whose caches now hold the prompts' slots
        return self.prompt_pass(args)(*args)[:prompts]

    def decode(
        self,
        first: torch.Tensor,
        mask: torch.Tensor,
        last_pos: torch.Tensor,
        n_tokens: int,
        pick: Callable,
        rows: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """After `prefill`: first [R] the token it picked, mask [R, L] the prompts' padding, last_pos [R, 1] the
        last prompt position, rows [R] the prompt each sequence continues (None: each prompt once) -> ids
        [R, n_tokens]."""
        sequences, length = mask.shape
        padded, size = padded_batch(sequences), padded_length(length + n_tokens - 1)
        prompted = self.caches[self.prompted]
        keys, values = self.cache(padded, size, prompted[0])
        if rows is not None:  # sequences that share a prompt start from copies of its slots (indexing copies first)
            for kept, source in zip(keys + values, prompted):
                kept[:sequences, :, :length] = source[rows, :, :length]
        # padding rows attend to slot 0 only (their outputs are dropped): never a row with nothing to attend to
        prompt = mask.new_zeros(padded, size, dtype=torch.bool)
        prompt[:sequences, :length] = mask.bool()
        prompt[sequences:, 0] = True
        slots = torch.arange(size, device=mask.device)
        written = torch.arange(length, length + n_tokens - 1, device=mask.device)  # the slot each step writes
        # per step: the prompt and the tokens decoded so far, this one included, over the slots 0..t only (the
        # step reads no slot past t); built once for all steps
        visible = prompt[None] | ((slots >= length) & (slots <= written[:, None]))[:, None]  # [M-1, R, C]
        positions = torch.zeros(padded, n_tokens - 1, dtype=last_pos.dtype, device=mask.device)
        positions[:sequences] = last_pos + torch.arange(1, n_tokens, device=mask.device)
        cos, sin = self.lm.rotary_emb(keys[0], positions)  # [R, M-1, hd]
        cos, sin = cos.transpose(0, 1).contiguous(), sin.transpose(0, 1).contiguous()  # [M-1, R, hd]: a step's is contiguous
        tokens = [first]
        step_in = first.new_zeros(padded)
        for i in range(n_tokens - 1):
            step_in[:sequences] = tokens[-1]
            args = (step_in, written[i : i + 1], cos[i, :, None], sin[i, :, None])
            if self.cuda:  # a CUDA graph is recorded per shape: there every step reads all C slots, the unwritten ones masked
                with inductor_config.patch(**QUIET):
                    logits = self.cuda_step(step_in.clone(), *args[1:], visible[i, :, None, None], *keys, *values)
            else:
                args = (*args, visible[i, :, None, None, : length + i + 1].contiguous(), *keys, *values)
                logits = self.cpu_step(args)(*args)
            tokens.append(pick(logits[:sequences]))
        return torch.stack(tokens, 1)
