"""Building a VLA from config, and saving/loading a trained policy.

A policy folder holds only what trained (model.safetensors: the trainable tensors, i.e. the whole
backbone for full fine-tuning or just the adapter for LoRA), plus what is needed to rebuild the
rest: policy.json (model/head/LoRA config, horizon, prompt), tokenizer.json, normalizer.json
(action statistics and mask) and config.yaml (the resolved run config, for provenance).
It is written to a temporary folder and renamed, so a half-written policy never exists.
"""

from __future__ import annotations

import os
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from vista_exp.actions.normalizer import Normalizer
from vista_exp.data.prompts import PromptTemplate
from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, open_safetensors, read_json, write_json, write_safetensors
from vista_exp.models.backbones import build_backbone
from vista_exp.models.heads import build_head
from vista_exp.models.lora import apply_lora, merge_adapter
from vista_exp.models.text_tokenizer import WordTokenizer
from vista_exp.models.vla import VLA
from vista_exp.snapshots import snapshot_fingerprint

FORMAT = "vista-policy"


def build_tokenizer(model_cfg: DictConfig, instructions: list[str], prompts: list[PromptTemplate], horizon: int, n_bins: int):
    """A released checkpoint's own tokenizer (model.path), or a word vocabulary from every prompt the model will
    see (each template x each instruction) for a backbone trained from scratch."""
    if model_cfg.get("path"):
        from vista_exp.models.hf_tokenizer import HFTokenizer

        return HFTokenizer.from_folder(str(model_cfg.path), n_bins)
    texts = [p.render(task, horizon) for p in prompts for task in instructions]
    return WordTokenizer.from_texts(texts, n_action_bins=n_bins, vocab_size=model_cfg.get("vocab_size"))


def load_tokenizer(folder: Path):
    """The tokenizer a policy folder saved (its own files, whichever kind)."""
    from vista_exp.models.hf_tokenizer import META, HFTokenizer

    return HFTokenizer.load(folder) if (folder / META).exists() else WordTokenizer.load(folder)


def build_vla(
    model_cfg: DictConfig, head_cfg: DictConfig, tokenizer: WordTokenizer, normalizer: Normalizer, horizon: int, prompt: PromptTemplate
) -> VLA:
    backbone, spec = build_backbone(model_cfg, tokenizer)
    backbone = apply_lora(backbone, model_cfg.get("lora"), build_head(head_cfg).unused)
    vla = VLA(
        backbone,
        spec,
        tokenizer,
        normalizer,
        horizon,
        prompt,
        n_bins=int(head_cfg.n_bins),
        decode_support=str(head_cfg.get("decode_support", "full")),
        temperature=float(head_cfg.get("temperature", 0.0)),
    )
    vla.set_head(head_cfg)
    return vla


def set_gradient_checkpointing(vla: VLA, on: bool) -> None:
    """Recompute each transformer block's activations in the backward instead of storing them (the LM's and
    the towers' blocks): about a third more compute for a fraction of the activation memory."""
    base = vla.llava
    if on:
        base.gradient_checkpointing_enable(gradient_checkpointing_kwargs={"use_reentrant": False})
    elif any(getattr(m, "gradient_checkpointing", False) is True for m in base.modules()):
        base.gradient_checkpointing_disable()


def trained_state(vla: VLA) -> dict[str, torch.Tensor]:
    """What trained: backbone tensors (all of them, or the adapter) and the OFT head, by VLA parameter name."""
    return {n: p.detach().cpu().contiguous() for n, p in vla.named_parameters() if p.requires_grad}


def save_policy(
    vla: VLA,
    folder: str | Path,
    model_cfg: DictConfig,
    head_cfg: DictConfig,
    run_cfg: DictConfig | None = None,
    data: dict | None = None,
    parent: str | None = None,
    adapter: DictConfig | None = None,
    state: dict[str, torch.Tensor] | None = None,
) -> Path:
    """data: what evaluation must know about the training data (suite, tasks, render size, gripper convention).
    state: the trained tensors (trained_state(vla) unless given: a sharded model's are gathered by the caller).
    parent/adapter: a later stage stores only its adapter; loading rebuilds the parent policy, merges its
    adapter and adds this one (so no stage stores a second copy of the weights)."""
    folder = Path(folder)
    model = OmegaConf.to_container(model_cfg, resolve=True)
    base = None
    if model.get("path"):  # a released snapshot: where it is, relative to this folder, and which one it is
        snapshot = Path(str(model["path"])).resolve()
        model["path"] = os.path.relpath(snapshot, folder.resolve())
        base = snapshot_fingerprint(snapshot)
    with atomic_path(folder, is_dir=True) as tmp:
        write_safetensors(trained_state(vla) if state is None else state, tmp / "model.safetensors")
        vla.tokenizer.save(tmp)
        write_json(tmp / "normalizer.json", vla.normalizer.to_dict())
        write_json(
            tmp / "policy.json",
            {
                "format": FORMAT,
                "version": 1,
                "horizon": vla.horizon,
                "action_dim": vla.action_dim,
                "model": model,
                "base_fingerprint": base,
                "head": OmegaConf.to_container(head_cfg, resolve=True),
                "prompt": {"template": vla.prompt.template, "wrapper": vla.prompt.wrapper, "cleaning": vla.prompt.cleaning},
                "data": data or {},
                # relative to this policy folder: the store keeps working when mounted elsewhere or moved whole
                "parent": os.path.relpath(Path(parent).resolve(), folder.resolve()) if parent else None,
                "adapter": OmegaConf.to_container(adapter, resolve=True) if adapter is not None else None,
            },
        )
        if run_cfg is not None:
            (tmp / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg, resolve=True))
    return folder


# OpenVLA's single-action prompt, which its released fine-tuned checkpoints were trained with
OPENVLA_PROMPT = PromptTemplate("What action should the robot take to {task}?", "In: {prompt}\nOut: ", cleaning="openvla")


def is_snapshot(path: Path) -> bool:
    """A released OpenVLA snapshot folder (config.json and weights, no policy.json of ours)."""
    return not (path / "policy.json").exists() and (path / "config.json").exists()


def default_unnorm_key(statistics: dict, suite: str | None) -> str:
    """OpenVLA's choice: the suite's name, or its `_no_noops` variant (the LIBERO releases' keys)."""
    for key in [suite, f"{suite}_no_noops"] if suite else []:
        if key in statistics:
            return key
    if len(statistics) == 1:
        return next(iter(statistics))
    from vista_exp.errors import VistaError

    raise VistaError(
        f"the checkpoint's dataset statistics hold {sorted(statistics)}; which one un-normalizes the actions is not clear",
        "set eval.unnorm_key to one of them",
    )


def released_dtype(config: dict) -> str:
    """model.dtype for a snapshot: the torch_dtype its config.json names, else auto."""
    dtype = str(config.get("torch_dtype"))
    return dtype if dtype in ("bfloat16", "float16", "float32") else "auto"


def snapshot_info(path: Path, unnorm_key: str | None = None, suite: str | None = None) -> dict:
    """What a released snapshot is as a policy (the fields of our policy.json): OpenVLA's H = 1 discrete head, its
    prompt, the statistics under unnorm_key, LIBERO frames rendered at 256 px with LIBERO's settings, the
    augmentation its LIBERO releases trained with (so evaluation centre-crops), its RLDS frames (JPEG, lanczos3:
    eval.image_pipeline=auto rebuilds them from each rendered frame) and OpenVLA's gripper convention.
    Its weights stay in the dtype config.json says they were released in (OpenVLA-7B: bfloat16, 15 GB, which a
    24 GiB machine holds; in float32 it would take 30 GB); without one, model.dtype's auto."""
    from vista_exp.models.checkpoint import dataset_statistics, read_config

    config = read_config(path)
    statistics = dataset_statistics(path)
    key = unnorm_key or default_unnorm_key(statistics, suite)
    normalizer = Normalizer.from_openvla(statistics, key)
    data_suite = key.removesuffix("_no_noops")
    info = {
        "format": "openvla-snapshot",
        "horizon": 1,
        "action_dim": normalizer.action_dim,
        "unnorm_key": key,
        "model": {
            "name": "prismatic",
            "builder": "vista_exp.models.backbones.build_prismatic",
            "path": str(path),
            "dtype": released_dtype(config),
            "image_size": int((config.get("image_sizes") or [224])[0]),
            "attn_implementation": "sdpa",
            "lora": None,
        },
        "head": {"_target_": "vista_exp.models.heads.DiscreteHead", "name": "discrete", "n_bins": int(config.get("n_action_bins", 256))},
        "prompt": {"template": OPENVLA_PROMPT.template, "wrapper": OPENVLA_PROMPT.wrapper, "cleaning": OPENVLA_PROMPT.cleaning},
        "normalizer": normalizer.to_dict(),
        "data": {
            "suite": data_suite if data_suite.startswith("libero") else None,
            "render_size": 256,
            "fast_render": False,
            "augment": True,
            "gripper": "openvla",
            "image_pipeline": "openvla_rlds",
        },
    }
    # a snapshot of our own (vista-snapshot export) says how it was trained: its chunk, head, prompt and data
    own = config.get("vista_policy") or {}
    return {**info, **{k: own[k] for k in ("horizon", "head", "prompt", "data") if own.get(k) is not None}}


def policy_info(path: str | Path, unnorm_key: str | None = None, suite: str | None = None) -> dict:
    """policy.json of a trained policy (with its normalizer), or the same fields for a released snapshot."""
    path = Path(path)
    if is_snapshot(path):
        return snapshot_info(path, unnorm_key, suite)
    if not (path / "policy.json").exists():
        raise VistaError(
            f"no policy at '{path}'", "set policy= to the policy/ folder of a training job, or to a released OpenVLA snapshot folder"
        )
    return {**read_json(path / "policy.json"), "normalizer": read_json(path / "normalizer.json")}


def load_snapshot_policy(path: Path, unnorm_key: str | None = None, suite: str | None = None, device: str | torch.device = "cpu") -> VLA:
    """A released OpenVLA snapshot as a policy (evaluation of OpenVLA's own checkpoints with our runner)."""
    from vista_exp.models.hf_tokenizer import HFTokenizer

    info = snapshot_info(path, unnorm_key, suite)
    vla = build_vla(
        OmegaConf.create(info["model"]),
        OmegaConf.create(info["head"]),
        HFTokenizer.from_folder(path),
        Normalizer.from_dict(info["normalizer"]),
        info["horizon"],
        PromptTemplate(**info["prompt"]),
    )
    vla.data_info = info["data"]
    return vla.to(device).eval()


def parent_folder(path: Path, meta: dict) -> Path | None:
    """The folder of the policy this one is an adapter on (stored relative to `path`)."""
    parent = meta.get("parent")
    return None if not parent else (path / parent).resolve()


def base_snapshot(path: Path, meta: dict, base_path: str | Path | None) -> Path | None:
    """The released snapshot a policy was trained from: base_path (where it is now) or where policy.json says,
    relative to the policy folder; its fingerprint must be the recorded one. None for a policy built from scratch."""
    stored = meta["model"].get("path")
    if not stored:
        return None
    base = Path(base_path).expanduser().resolve() if base_path else (path / stored).resolve()
    if not base.is_dir():
        raise VistaError(
            f"the policy at '{path}' was trained from the released snapshot at '{base}', which is not there",
            "pass where that snapshot is now: model.path=<snapshot folder> (vista-eval model.path=...)",
        )
    found = snapshot_fingerprint(base)
    if meta.get("base_fingerprint") and found != meta["base_fingerprint"]:
        raise VistaError(
            f"the snapshot at '{base}' is not the one the policy at '{path}' was trained from (its config or weight files differ)",
            "point model.path at the snapshot the policy was trained on",
        )
    return base


def read_weights(file: Path) -> dict[str, torch.Tensor]:
    """A policy's model.safetensors; missing, truncated or not safetensors is a VistaError naming it."""
    fix = "the policy folder is damaged: train it again (vista-run retrains a stage whose artifact folder you delete)"
    if not file.exists():
        raise VistaError(f"the policy's weights '{file}' are missing", fix)
    with open_safetensors(file, fix) as f:
        return {name: f.get_tensor(name) for name in f.keys()}  # safe_open is not a mapping


def load_policy(
    path: str | Path,
    device: str | torch.device = "cpu",
    unnorm_key: str | None = None,
    suite: str | None = None,
    merged: bool = True,
    base_path: str | Path | None = None,
    _chain: tuple[Path, ...] = (),
) -> VLA:
    """Restore a policy saved by `save_policy` (or a released OpenVLA snapshot), in eval mode.

    merged: fold a LoRA policy's adapter into its weights (as the next stage's start does anyway). The function is
    the same up to float rounding, and each adapted linear layer then costs one matmul instead of three: 1.64-1.75x
    faster decoding of the cpu profile's Stage 2 policies (benchmarks/adapter_merge.py). False keeps the peft adapter (to inspect it).
    base_path: where the released snapshot the policy was trained from is now, if it moved (model.path)."""
    path = Path(path)
    if path.resolve() in _chain:
        raise VistaError(
            f"the policy at '{path}' is its own ancestor (its policy.json parent chain loops)",
            "the policy folders were edited or moved into each other; retrain or restore them",
        )
    if is_snapshot(path):
        return load_snapshot_policy(path, unnorm_key, suite, device)
    if not (path / "policy.json").exists():
        raise VistaError(f"no policy at '{path}' (missing policy.json)", "pass the folder a training run saved its policy to")
    meta = read_json(path / "policy.json")
    needed = ("adapter", "head") if isinstance(meta, dict) and meta.get("parent") else ("model", "head", "horizon", "prompt")
    if not isinstance(meta, dict) or any(k not in meta for k in needed):
        raise VistaError(
            f"'{path / 'policy.json'}' is not a vista-exp policy description (it needs {', '.join(needed)})",
            "pass a folder a training run saved its policy to; if it is one, it is damaged: train it again",
        )
    parent = parent_folder(path, meta)
    if parent is not None:
        if not (parent / "policy.json").exists():
            raise VistaError(
                f"the policy at '{path}' is an adapter on '{parent}', which is gone",
                "keep the artifact store the pipeline wrote (or retrain the earlier stages)",
            )
        vla = load_policy(parent, merged=False, base_path=base_path, _chain=(*_chain, path.resolve()))  # new_adapter merges it
        vla.new_adapter(OmegaConf.create(meta["adapter"]))
        if meta["head"]["name"] != vla.head.name:  # e.g. an OFT student distilled from a discrete teacher
            vla.set_head(OmegaConf.create(meta["head"]))
    else:
        model_cfg, head_cfg = OmegaConf.create(meta["model"]), OmegaConf.create(meta["head"])
        base = base_snapshot(path, meta, base_path)
        if base is not None:
            model_cfg.path = str(base)
        vla = build_vla(
            model_cfg,
            head_cfg,
            load_tokenizer(path),
            Normalizer.from_dict(read_json(path / "normalizer.json")),
            meta["horizon"],
            PromptTemplate(**meta["prompt"]),
        )
    state = read_weights(path / "model.safetensors")
    expected = set(trained_state(vla))
    if vla.head.unused:
        # what an OFT student never runs (lm_head): its adapter there is saved untrained with the stage (it was
        # trainable when the student's adapter was added) and is not rebuilt at load
        state = {k: v for k, v in state.items() if k in expected or not any(f".{prefix}" in k for prefix in vla.head.unused)}
    if set(state) != expected:
        raise VistaError(
            f"the weights in '{path}' do not match its model config "
            f"({len(set(state) - expected)} unexpected, {len(expected - set(state))} missing tensors)",
            "the policy folder was altered or written by another version; retrain or restore it",
        )
    vla.load_state_dict(state, strict=False)
    vla.data_info = meta.get("data", {})
    if merged:
        vla.backbone = merge_adapter(vla.backbone)
    return vla.to(device).eval()
