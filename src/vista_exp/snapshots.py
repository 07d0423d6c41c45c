"""What a released OpenVLA snapshot folder and a policy folder hold, checked from the file names alone.

The checks read no weights and import no model code, so a command meets a wrong `model.path` or `policy=`
in its config validation, before any simulator, tokenizer or model is built, with every missing part in
one message.

A released snapshot (openvla/openvla-7b and its fine-tuned releases):
    config.json                        OpenVLA's Prismatic config
    model.safetensors.index.json       with model-0000N-of-0000M.safetensors, or one model.safetensors
    tokenizer.json or tokenizer.model  the Llama tokenizer
    dataset_statistics.json            the action statistics (or config.json's norm_stats): needed to act
A policy folder (models/policy.py): policy.json, normalizer.json, model.safetensors.
"""

from __future__ import annotations

import json
from pathlib import Path

INDEX = "model.safetensors.index.json"
SINGLE = "model.safetensors"
STATISTICS = "dataset_statistics.json"
TOKENIZER_FILES = ("tokenizer.json", "tokenizer.model")
POLICY_FILES = ("policy.json", "normalizer.json", "model.safetensors")
EXPERT = "expert"  # policy=expert: each simulator's scripted expert acts (checks the evaluation loop itself, no model)


def snapshot_problems(path: Path, to_act: bool) -> list[str]:
    """What `path` lacks to be a released snapshot ([] when complete). to_act: its action statistics are needed
    too (evaluation un-normalises with them; training computes its own from the store)."""
    if not path.exists():
        return [f"'{path}' names no folder"]
    if not path.is_dir():
        return [f"'{path}' is a file, not a snapshot folder"]
    lacks = []
    if not (path / "config.json").is_file():
        lacks.append("config.json")
    if (path / INDEX).is_file():
        try:
            shards = sorted(set(json.loads((path / INDEX).read_text()).get("weight_map", {}).values()))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            shards = None
        if shards is None:
            lacks.append(f"a readable {INDEX}")
        else:
            lacks += [f"the shard {s} that {INDEX} lists" for s in shards if not (path / s).is_file()]
    elif not (path / SINGLE).is_file():
        lacks.append(f"weights ({INDEX} with its model-*.safetensors shards, or {SINGLE})")
    if not any((path / f).is_file() for f in TOKENIZER_FILES):
        lacks.append("a tokenizer (tokenizer.json or tokenizer.model)")
    if to_act and not (path / STATISTICS).is_file() and not _has_norm_stats(path / "config.json"):
        lacks.append(f"action statistics ({STATISTICS}, or norm_stats in config.json)")
    return [f"'{path}' lacks {', '.join(lacks)}"] if lacks else []


def policy_problems(path: Path) -> list[str]:
    """What `path` lacks to be a policy to evaluate: a policy folder of ours, or a released snapshot (or the
    scripted expert, EXPERT)."""
    if str(path) == EXPERT:
        return []
    if not path.exists():
        return [f"'{path}' names no folder"]
    if (path / "policy.json").exists():
        lacks = [f for f in POLICY_FILES if not (path / f).is_file()]
        return [f"the policy folder '{path}' lacks {', '.join(lacks)}"] if lacks else []
    if (path / "config.json").exists():
        return snapshot_problems(path, to_act=True)
    return [f"'{path}' is neither a policy folder (policy.json) nor a released snapshot (config.json)"]


def _has_norm_stats(config: Path) -> bool:
    try:
        return bool(json.loads(config.read_text()).get("norm_stats"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
        return False


def snapshot_fingerprint(folder: Path) -> str:
    """A released snapshot's identity: its config and the names and sizes of its weight files (hashing 15 GB
    of weights for every run would cost minutes)."""
    import hashlib

    h = hashlib.sha256()
    for path in sorted(folder.glob("*")):
        if path.is_file() and (path.suffix in (".safetensors", ".json", ".model") or path.name.endswith(".index.json")):
            h.update(f"{path.name}:{path.stat().st_size}".encode())
            if path.suffix == ".json":
                h.update(path.read_bytes())
    return h.hexdigest()
