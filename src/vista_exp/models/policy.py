"""Building a VLA from config, and saving/loading a trained policy.

A policy folder holds only what trained (model.safetensors: the trainable tensors, i.e. the whole
backbone for full fine-tuning or just the adapter for LoRA), plus what is needed to rebuild the
rest: policy.json (model/head/LoRA config, horizon, prompt), tokenizer.json, normalizer.json
(action statistics and mask) and config.yaml (the resolved run config, for provenance).
It is written to a temporary folder and renamed, so a half-written policy never exists.
"""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf
from safetensors.torch import load_file, save_file

from vista_exp.actions import Normalizer
from vista_exp.data.prompts import PromptTemplate
from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, read_json, write_json
from vista_exp.models.backbones import build_backbone
from vista_exp.models.lora import apply_lora, next_stage_adapter
from vista_exp.models.text_tokenizer import WordTokenizer
from vista_exp.models.vla import VLA

FORMAT = "vista-policy"


def build_tokenizer(model_cfg: DictConfig, instructions: list[str], prompts: list[PromptTemplate], horizon: int,
                    n_bins: int):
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


def build_vla(model_cfg: DictConfig, head_cfg: DictConfig, tokenizer: WordTokenizer, normalizer: Normalizer,
              horizon: int, prompt: PromptTemplate) -> VLA:
    backbone, spec = build_backbone(model_cfg, tokenizer)
    backbone = apply_lora(backbone, model_cfg.get("lora"))
    vla = VLA(backbone, spec, tokenizer, normalizer, horizon, prompt, n_bins=int(head_cfg.n_bins),
              decode_support=str(head_cfg.get("decode_support", "full")), temperature=float(head_cfg.get("temperature", 0.0)))
    vla.set_head(head_cfg)
    return vla


def trained_state(vla: VLA) -> dict[str, torch.Tensor]:
    """What trained: backbone tensors (all of them, or the adapter) and the OFT head, by VLA parameter name."""
    return {n: p.detach().cpu().contiguous() for n, p in vla.named_parameters() if p.requires_grad}


def save_policy(vla: VLA, folder: str | Path, model_cfg: DictConfig, head_cfg: DictConfig,
                run_cfg: DictConfig | None = None, data: dict | None = None, parent: str | None = None,
                adapter: DictConfig | None = None) -> Path:
    """data: what evaluation must know about the training data (suite, tasks, render size, gripper convention).
    parent/adapter: a later stage stores only its adapter; loading rebuilds the parent policy, merges its
    adapter and adds this one (so no stage stores a second copy of the weights)."""
    folder = Path(folder)
    with atomic_path(folder, is_dir=True) as tmp:
        save_file(trained_state(vla), str(tmp / "model.safetensors"))
        vla.tokenizer.save(tmp)
        write_json(tmp / "normalizer.json", vla.normalizer.to_dict())
        write_json(tmp / "policy.json", {
            "format": FORMAT, "version": 1, "horizon": vla.horizon, "action_dim": vla.action_dim,
            "model": OmegaConf.to_container(model_cfg, resolve=True),
            "head": OmegaConf.to_container(head_cfg, resolve=True),
            "prompt": {"template": vla.prompt.template, "wrapper": vla.prompt.wrapper},
            "data": data or {},
            "parent": parent,
            "adapter": OmegaConf.to_container(adapter, resolve=True) if adapter is not None else None,
        })
        if run_cfg is not None:
            (tmp / "config.yaml").write_text(OmegaConf.to_yaml(run_cfg, resolve=True))
    return folder


def load_policy(path: str | Path, device: str | torch.device = "cpu") -> VLA:
    """Restore a policy saved by `save_policy`, in eval mode."""
    path = Path(path)
    if not (path / "policy.json").exists():
        raise VistaError(f"no policy at '{path}' (missing policy.json)", "pass the folder a training run saved its policy to")
    meta = read_json(path / "policy.json")
    if meta.get("parent"):
        if not (Path(meta["parent"]) / "policy.json").exists():
            raise VistaError(f"the policy at '{path}' is an adapter on '{meta['parent']}', which is gone",
                             "keep the artifact store the pipeline wrote (or retrain the earlier stages)")
        vla = load_policy(meta["parent"])
        vla.backbone = next_stage_adapter(vla.backbone, OmegaConf.create(meta["adapter"]))
        if meta["head"]["name"] != vla.head_name:  # e.g. an OFT student distilled from a discrete teacher
            vla.set_head(OmegaConf.create(meta["head"]))
    else:
        model_cfg, head_cfg = OmegaConf.create(meta["model"]), OmegaConf.create(meta["head"])
        vla = build_vla(model_cfg, head_cfg, load_tokenizer(path), Normalizer.from_dict(read_json(path / "normalizer.json")),
                        meta["horizon"], PromptTemplate(**meta["prompt"]))
    state = load_file(str(path / "model.safetensors"))
    expected = set(trained_state(vla))
    if set(state) != expected:
        raise VistaError(f"the weights in '{path}' do not match its model config "
                         f"({len(set(state) - expected)} unexpected, {len(expected - set(state))} missing tensors)",
                         "the policy folder was altered or written by another version; retrain or restore it")
    vla.load_state_dict(state, strict=False)
    vla.data_info = meta.get("data", {})
    return vla.to(device).eval()
