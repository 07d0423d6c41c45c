"""Memory per device of a training stage, from the model's shapes alone (a meta-device model: no weights needed).

    parameters   every parameter of the model in its dtype (for LoRA: the frozen base)
    adapter      the LoRA adapter's parameters in float32 (0 when the whole model trains)
    gradients    one float32 gradient per trainable parameter
    optimizer    Adam's two float32 moments per trainable parameter
    activations  what backward keeps: per sequence token and decoder layer, the tensors a pre-norm Llama block
                 with LoRA saves, plus the vision towers' per patch and block when they train, times the
                 forward passes the stage makes (Stage 1: policy and reference over chosen and rejected
                 chunks; Stage 2: student and teacher; the reference and teacher keep nothing for backward)

The activation coefficients are counted per layer from what each op saves (see `layer_activation_bytes`);
`benchmarks/openvla_memory.py` compares them with the bytes actually saved on prismatic_tiny, and
`benchmarks/openvla_7b_width.py` each stage's measured peak at OpenVLA-7B's width. The estimate counts live
tensors: on the CPU, glibc's malloc keeps the forward's freed intermediates resident as well (about 1 GiB at
7B width, batch 1), unless its mmap threshold is fixed (MALLOC_MMAP_THRESHOLD_=131072 in the environment).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import torch
from torch import nn

GB = 2**30


@dataclass
class MemoryEstimate:
    parameters: int
    adapter: int
    gradients: int
    optimizer: int
    activations: int

    @property
    def total(self) -> int:
        return self.parameters + self.adapter + self.gradients + self.optimizer + self.activations

    def summary(self) -> str:
        parts = ", ".join(f"{k} {v / GB:.2f}" for k, v in self.__dict__.items())
        return f"estimated memory per device: {self.total / GB:.2f} GiB ({parts} GiB)"


def lora_parameter_count(model: nn.Module, lora_cfg) -> int:
    """Adapter parameters LoRA adds: r * (in + out) per targeted nn.Linear."""
    from vista_exp.models.lora import target_modules

    targets = target_modules(model, str(lora_cfg.target_modules))
    match = (lambda n: n in set(targets)) if isinstance(targets, list) else (lambda n: re.fullmatch(targets, n) is not None)
    r = int(lora_cfg.r)
    return sum(r * (m.in_features + m.out_features) for n, m in model.named_modules() if isinstance(m, nn.Linear) and match(n))


def trainable_parameter_count(model: nn.Module, lora_cfg) -> int:
    """The adapter's size (counted in place when the model already carries it), or every parameter that runs."""
    if lora_cfg is not None:
        present = sum(p.numel() for n, p in model.named_parameters() if "lora_" in n)
        return present or lora_parameter_count(model, lora_cfg)
    from vista_exp.models.lora import never_run

    skip = never_run(model)
    return sum(p.numel() for n, p in model.named_parameters() if not any(n.startswith(s) for s in skip))


def layer_activation_bytes(hidden: int, ffn: int, heads_dim: int, lora_rank: int, dtype_bytes: int) -> int:
    """Bytes one decoder layer keeps for backward per token: the residual input, both RMSNorm outputs (plus
    their float32 1/rms), q, k, v after the projections, q and k after rotary, the attention output and its
    logsumexp, the MLP's gate, up, SiLU(gate) and product, and for each of the 7 LoRA'd projections the
    rank-r intermediate. `heads_dim`: the k/v width (grouped-query attention: fewer than hidden)."""
    per_token = (3 * hidden + 2 * hidden + 2 * heads_dim + 2 * hidden + 2 * heads_dim + hidden) + 4 * ffn + 7 * lora_rank
    return per_token * dtype_bytes + 2 * 4  # the two norms' float32 1/rms


def vit_block_activation_bytes(dim: int, mlp: int, lora_rank: int, dtype_bytes: int) -> int:
    """A ViT block per token: both LayerNorm inputs and outputs, qkv, the attention output, fc1 and GELU(fc1),
    and the LoRA intermediates of its 4 linear layers."""
    return (4 * dim + 3 * dim + dim + 2 * mlp + 4 * lora_rank) * dtype_bytes


def activation_bytes(
    model: nn.Module,
    batch: int,
    seq_len: int,
    dtype_bytes: int,
    lora_rank: int,
    vision_trains: bool,
    passes: int = 1,
    checkpointing: bool = False,
    images: int | None = None,
) -> int:
    """Activations kept for backward by `passes` trained forward passes of `batch` sequences of `seq_len`, whose
    images are encoded `images` times per sample with gradients (default: once per pass).
    checkpointing (model.gradient_checkpointing): each block keeps only its input, and the backward recomputes
    one block at a time, so one block's activations (the largest) are added once."""
    lm = model.model.language_model
    cfg = lm.config
    kv = cfg.hidden_size // cfg.num_attention_heads * cfg.num_key_value_heads
    layer = layer_activation_bytes(cfg.hidden_size, cfg.intermediate_size, kv, lora_rank, dtype_bytes) * seq_len
    kept = cfg.hidden_size * dtype_bytes * seq_len if checkpointing else layer  # per decoder layer and sequence
    language, vision, largest = cfg.num_hidden_layers * kept, 0, layer
    tower = model.model.vision_tower
    if vision_trains and hasattr(tower, "featurizer"):
        for vit in (tower.featurizer, tower.fused_featurizer):
            s = vit.spec
            tokens = s.patches + s.prefix_tokens
            block = tokens * vit_block_activation_bytes(s.dim, s.mlp, lora_rank, dtype_bytes)
            vision += (s.depth - 1) * (tokens * s.dim * dtype_bytes if checkpointing else block)
            largest = max(largest, block)
    encodings = passes if images is None else images
    return (language * passes + vision * encodings) * batch + (largest * batch if checkpointing else 0)


def estimate(
    model: nn.Module,
    passes: int,
    batch: int,
    seq_len: int,
    lora_cfg,
    weight_dtype: torch.dtype,
    activation_dtype: torch.dtype | None = None,
    checkpointing: bool = False,
    images: int | None = None,
) -> MemoryEstimate:
    """The memory one device needs to train `model` (a meta-device model is enough) in a stage that makes `passes`
    trained forward passes per step (StageModule.trained_passes; a frozen reference or teacher keeps nothing): batch sequences
    of seq_len tokens per device, weights in weight_dtype, activations in activation_dtype (default: the same),
    each block's activations recomputed in the backward when checkpointing, each sample's image encoded with
    gradients `images` times (default: once per pass)."""
    weight_bytes = torch.tensor([], dtype=weight_dtype).element_size()
    act_bytes = torch.tensor([], dtype=activation_dtype or weight_dtype).element_size()
    n_train = trainable_parameter_count(model, lora_cfg)
    lora = lora_cfg is not None
    vision = not lora or str(lora_cfg.target_modules) == "all_linear"
    base = sum(p.numel() for n, p in model.named_parameters() if "lora_" not in n)
    return MemoryEstimate(
        parameters=base * weight_bytes,
        adapter=n_train * 4 if lora else 0,
        gradients=n_train * 4,
        optimizer=2 * n_train * 4,
        activations=activation_bytes(
            model, batch, seq_len, act_bytes, int(lora_cfg.r) if lora else 0, vision, passes, checkpointing, images
        ),
    )


def saved_activation_bytes(fn) -> int:
    """Bytes of the distinct tensors autograd saves for backward while fn() runs (the measured counterpart)."""
    seen: dict[tuple, int] = {}

    def pack(t: torch.Tensor):
        key = (t.untyped_storage().data_ptr(), t.storage_offset(), tuple(t.shape), t.dtype)
        seen[key] = t.numel() * t.element_size()
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        fn()
    return sum(seen.values())


class PeakMemory:
    """Peak memory of the spans of this process between marks: the CUDA allocator's on a GPU, else the resident
    set's high-water mark (Linux's VmHWM, reset at each mark through /proc/self/clear_refs; where it cannot be
    reset, each span's peak is the peak since the process started)."""

    def __init__(self, cuda: bool):
        self.cuda, self.reset = cuda, True
        self.start = self.now()
        self.marks: dict[str, float] = {}
        self.restart()

    def now(self) -> int:
        return torch.cuda.memory_allocated() if self.cuda else proc_status("VmRSS")

    def restart(self) -> None:
        if self.cuda:
            torch.cuda.reset_peak_memory_stats()
            return
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
        except OSError:
            self.reset = False

    def mark(self, span: str) -> None:
        """End the span `span`: its peak and what is held at its end are recorded; the next span starts."""
        peak = torch.cuda.max_memory_allocated() if self.cuda else proc_status("VmHWM")
        self.marks[f"{span}_peak_gib"] = round(peak / GB, 3)
        self.marks[f"after_{span}_gib"] = round(self.now() / GB, 3)
        self.restart()

    def measured(self) -> dict:
        """{"device", "start_gib", <span>_peak_gib and after_<span>_gib per mark, "peaks_since"}."""
        return {
            "device": "cuda allocator" if self.cuda else "resident set",
            "start_gib": round(self.start / GB, 3),
            **self.marks,
            "peaks_since": "each span's start" if self.reset else "the process start",
        }


def proc_status(field: str) -> int:
    """A byte count from /proc/self/status (VmRSS: now; VmHWM: the high-water mark); 0 off Linux."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0
