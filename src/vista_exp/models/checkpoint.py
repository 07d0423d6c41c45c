"""OpenVLA's released checkpoint layout: reading it into the Prismatic model, and writing any Prismatic model in it.

A snapshot folder (e.g. openvla/openvla-7b, or openvla-7b-finetuned-libero-spatial) holds
    config.json                       model_type "openvla", timm_model_ids, image_sizes, text_config, norm_stats
    model-0000N-of-0000M.safetensors  the tensors, under timm / Prismatic names
    model.safetensors.index.json      {"metadata": {"total_size"}, "weight_map": {tensor name: shard file}}
    tokenizer.json, tokenizer_config.json, special_tokens_map.json   Llama-2's tokenizer (+ <PAD> = 32000)
    dataset_statistics.json           {unnorm_key: {"action": {q01, q99, min, max, mean, std, mask}, ...}}

Names map by prefix onto the Llava assembly of prismatic.py; the tower parts keep timm's names (fused
qkv, ls1.scale_factor, cls/reg tokens, pos_embed, attn_pool). Loading builds the model on the meta
device, allocates it once in the target dtype, and copies tensors in shard by shard, one at a time:
never two copies of the weights in memory. A key that maps nowhere, or a parameter no key fills, is an
error that names them.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import torch
from torch import nn
from transformers import LlamaConfig

from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, open_safetensors, read_json, write_json, write_safetensors
from vista_exp.models.prismatic import build_llava
from vista_exp.models.vit import TIMM_TOWERS, ViTSpec

# released name prefix -> name prefix in the Llava assembly
PREFIXES = (
    ("vision_backbone.", "model.vision_tower."),
    ("projector.", "model.multi_modal_projector."),
    ("language_model.model.", "model.language_model."),
    ("language_model.lm_head.", "lm_head."),
)
INDEX = "model.safetensors.index.json"
DOWNLOAD_AGAIN = "download that file of the snapshot again (a cut download leaves it short)"
STATISTICS = "dataset_statistics.json"
ARCH = "no-align+fused-gelu-mlp"


def to_ours(name: str) -> str | None:
    for released, ours in PREFIXES:
        if name.startswith(released):
            return ours + name[len(released) :]
    return None


def to_released(name: str) -> str:
    for released, ours in PREFIXES:
        if name.startswith(ours):
            return released + name[len(ours) :]
    raise KeyError(f"{name} has no place in the released layout")


def read_config(path: Path) -> dict:
    """config.json of a snapshot, checked to be OpenVLA's fused-backbone Prismatic."""
    if not path.exists():
        raise VistaError(
            f"model.path '{path}' does not exist",
            "download the snapshot (e.g. openvla/openvla-7b) on a machine with network access and set model.path to its local folder",
        )
    cfg_path = path / "config.json"
    if not cfg_path.exists():
        raise VistaError(
            f"'{path}' has no config.json",
            "point model.path at the snapshot folder itself (config.json, model-*.safetensors, the tokenizer files)",
        )
    config = read_json(cfg_path, fix="download the snapshot again")
    kind, arch = config.get("model_type"), config.get("arch_specifier")
    if kind not in ("openvla", "prismatic") or not config.get("use_fused_vision_backbone") or arch != ARCH:
        raise VistaError(
            f"'{path}' holds a {kind!r} checkpoint (arch_specifier {arch!r}, fused vision backbone "
            f"{config.get('use_fused_vision_backbone')}), not OpenVLA's fused DINOv2 + SigLIP Prismatic",
            "use an OpenVLA snapshot (openvla/openvla-7b or its fine-tuned releases) with model=openvla_7b",
        )
    return config


def tower_specs(config: dict, path: Path) -> tuple[ViTSpec, ViTSpec]:
    """The two towers: from timm_model_ids (the released models), or spelled out under vista_towers (toy sizes)."""
    size = int((config.get("image_sizes") or [224])[0])
    if config.get("vista_towers"):
        return tuple(ViTSpec(**{**t, "image_size": size}) for t in config["vista_towers"])  # type: ignore[return-value]
    ids = list(config.get("timm_model_ids") or [])
    unknown = [i for i in ids if i not in TIMM_TOWERS]
    if len(ids) != 2 or unknown:
        raise VistaError(
            f"'{path}' names vision towers {ids}; this loader knows {sorted(TIMM_TOWERS)}",
            "use an OpenVLA snapshot with the dinosiglip-vit-so-224px backbone",
        )
    return tuple(ViTSpec(**{**asdict(TIMM_TOWERS[i]), "image_size": size}) for i in ids)  # type: ignore[return-value]


def text_config(config: dict) -> LlamaConfig:
    text = {
        k: v
        for k, v in (config.get("text_config") or {}).items()
        if k not in ("model_type", "architectures", "torch_dtype", "tie_word_embeddings")
    }
    # the released config keeps Llama's defaults (Llama-2 7B: 4096 wide, 32 layers, rms_norm_eps 1e-6)
    return LlamaConfig(**text, tie_word_embeddings=False)


def shard_files(path: Path) -> dict[str, list[str]]:
    """shard file -> the tensor names it holds (from the index, or a single model.safetensors)."""
    if list(path.glob("*.bin")) or list(path.glob("*.pt")) or list(path.glob("*.pth")):
        if not list(path.glob("*.safetensors")):
            raise VistaError(
                f"'{path}' holds PyTorch pickle weights (*.bin / *.pt), which can run code when loaded",
                "use the snapshot's safetensors files (OpenVLA's releases ship model-*.safetensors)",
            )
    index = path / INDEX
    if index.exists():
        weight_map = read_json(index).get("weight_map", {})
        files: dict[str, list[str]] = {}
        for name, file in weight_map.items():
            files.setdefault(file, []).append(name)
        missing = [f for f in files if not (path / f).exists()]
        if missing:
            raise VistaError(f"'{path}' lacks the shard(s) {missing} that {INDEX} lists", "download the missing shards")
        return files
    single = path / "model.safetensors"
    if single.exists():
        with open_safetensors(single, DOWNLOAD_AGAIN) as f:
            return {single.name: list(f.keys())}
    raise VistaError(
        f"'{path}' has no safetensors weights (no {INDEX}, no model.safetensors)",
        "download the snapshot's model-*.safetensors files and their index",
    )


def build_from_config(config: dict, path: Path, image_token_id: int, attn: str = "sdpa") -> nn.Module:
    featurizer, fused = tower_specs(config, path)
    with torch.device("meta"):
        return build_llava(featurizer, fused, text_config(config), image_token_id, attn)


SAFETENSORS_DTYPES = {
    "BF16": torch.bfloat16,
    "F16": torch.float16,
    "F32": torch.float32,
    "F64": torch.float64,
    "I64": torch.int64,
    "I32": torch.int32,
    "I16": torch.int16,
    "I8": torch.int8,
    "U8": torch.uint8,
    "BOOL": torch.bool,
}


class ShardReader:
    """A safetensors file's tensors read with plain file reads straight into their destination: no memory map,
    so loading a checkpoint holds its weights once (a mapped 5 GB shard's pages would count on top of them)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.file = open(self.path, "rb")  # closed by __exit__
        size = int.from_bytes(self.file.read(8), "little")
        self.header = json.loads(self.file.read(size))
        self.start = 8 + size

    def __enter__(self) -> ShardReader:
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()

    def shape(self, name: str) -> tuple[int, ...]:
        return tuple(self.header[name]["shape"])

    def read_into(self, name: str, dest: torch.Tensor) -> None:
        """Tensor `name` into dest (its shape; any dtype: a different one is converted, one tensor at a time)."""
        entry = self.header[name]
        stored = SAFETENSORS_DTYPES[entry["dtype"]]
        begin, end = entry["data_offsets"]
        buffer = dest if stored == dest.dtype and dest.is_contiguous() else torch.empty(tuple(entry["shape"]), dtype=stored)
        raw = buffer.reshape(-1).view(torch.uint8).numpy()  # the tensor's own bytes
        self.file.seek(self.start + begin)
        if self.file.readinto(memoryview(raw)) != end - begin:
            raise VistaError(f"'{self.path}' ends inside the tensor '{name}' (truncated?)", DOWNLOAD_AGAIN)
        if buffer is not dest:
            dest.copy_(buffer)


def load_released(
    path: str | os.PathLike, image_token_id: int, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu", attn: str = "sdpa"
) -> nn.Module:
    """The Prismatic model of a snapshot folder, every parameter from its safetensors, in `dtype` on `device`."""
    path = Path(path)
    config = read_config(path)
    files = shard_files(path)
    model = build_from_config(config, path, image_token_id, attn).to(dtype)
    model.to_empty(device=device)  # one uninitialised copy, filled below
    params = dict(model.named_parameters())
    filled, unexpected = set(), []
    for file, names in sorted(files.items()):
        with open_safetensors(path / file, DOWNLOAD_AGAIN):  # a cut or foreign shard is one message
            pass
        with ShardReader(path / file) as shard:
            for name in names:
                ours = to_ours(name)
                if ours not in params:
                    unexpected.append(name)
                    continue
                if name not in shard.header:
                    raise VistaError(f"{INDEX} puts '{name}' in {file}, which does not hold it", DOWNLOAD_AGAIN)
                if shard.shape(name) != tuple(params[ours].shape):
                    raise VistaError(
                        f"'{name}' in {file} has shape {list(shard.shape(name))}, the model expects {list(params[ours].shape)}",
                        "the checkpoint and its config.json disagree; download it again",
                    )
                shard.read_into(name, params[ours].data)
                filled.add(ours)
    missing = sorted(to_released(n) for n in set(params) - filled)
    if unexpected or missing:
        raise VistaError(
            f"the checkpoint at '{path}' does not match the Prismatic model: "
            f"{len(unexpected)} unexpected key(s) {unexpected[:10]}, {len(missing)} missing {missing[:10]}",
            "use an unmodified OpenVLA snapshot; a renamed or partial checkpoint cannot be loaded",
        )
    reset_buffers(model, device)
    return model


def reset_buffers(model: nn.Module, device) -> None:
    """Recompute the buffers that are derived, not stored (the rotary frequencies): to_empty left them unset."""
    lm = model.model.language_model
    with torch.device(device):
        lm.rotary_emb = type(lm.rotary_emb)(config=lm.config)


def released_state(model: nn.Module) -> dict[str, torch.Tensor]:
    """Every parameter of the Prismatic model under its released name."""
    return {to_released(n): p.detach() for n, p in model.named_parameters()}


def save_released(
    model: nn.Module, folder: str | os.PathLike, config: dict, tokenizer=None, statistics: dict | None = None, shard_bytes: int = 4 * 2**30
) -> Path:
    """Write `model` as a snapshot: config.json (`config`, completed), sharded safetensors + index, the
    tokenizer (a transformers tokenizer: save_pretrained) and dataset_statistics.json. Atomic."""
    folder = Path(folder)
    state = {k: v.contiguous().cpu() for k, v in released_state(model).items()}
    shards, current, size = [], {}, 0
    for name, tensor in state.items():
        nbytes = tensor.numel() * tensor.element_size()
        if current and size + nbytes > shard_bytes:
            shards.append(current)
            current, size = {}, 0
        current[name] = tensor
        size += nbytes
    shards.append(current)
    with atomic_path(folder, is_dir=True) as tmp:
        weight_map = {}
        for i, shard in enumerate(shards, 1):
            file = f"model-{i:05d}-of-{len(shards):05d}.safetensors"
            write_safetensors(shard, tmp / file, metadata={"format": "pt"})
            weight_map.update({name: file for name in shard})
        total = sum(t.numel() * t.element_size() for t in state.values())
        write_json(tmp / INDEX, {"metadata": {"total_size": total}, "weight_map": weight_map})
        write_json(tmp / "config.json", config)
        if tokenizer is not None:
            tokenizer.save_pretrained(str(tmp))
        if statistics is not None:
            write_json(tmp / STATISTICS, statistics)
    return folder


def dataset_statistics(path: str | os.PathLike) -> dict:
    """dataset_statistics.json of a snapshot (falls back to config.json's norm_stats)."""
    path = Path(path)
    if (path / STATISTICS).exists():
        return read_json(path / STATISTICS)
    return read_config(path).get("norm_stats") or {}
