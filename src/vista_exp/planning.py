"""What a command will do, read off its composed config before any work starts: a stage's head, optimizer
steps and batch plan over the devices; an evaluation's shard, render size and device. The commands and
validate.py (which checks a config before any command runs) share these."""

from __future__ import annotations

import math

from omegaconf import DictConfig, OmegaConf

from vista_exp.distributed import BatchPlan, plan_batch, world_size
from vista_exp.errors import VistaError


def stage_head(cfg: DictConfig, stage: DictConfig) -> DictConfig:
    """The head a stage trains: its own `head` node (a stage's or experiment's `/head@<key>.head: <name>`
    default, or `+head@<key>.head=<name>` on the command line), or the run's head group when null."""
    return stage.head if isinstance(stage.get("head"), DictConfig) else cfg.head


def stage_steps(cfg: DictConfig, stage: DictConfig, samples: int | None = None) -> int:
    """Optimizer steps: stage.epochs passes over the stage's `samples` training samples at its global batch
    (rounded up), where set; else stage.max_steps, or trainer.max_steps. Then times stage.steps_scale."""
    if stage.get("epochs"):
        if samples is None:
            raise ValueError("stage.epochs needs the size of the stage's training set")
        steps = math.ceil(float(stage.epochs) * int(samples) / stage_batch_size(cfg, stage))
    else:
        steps = int(stage.max_steps or cfg.trainer.max_steps)
    return int(round(steps * float(stage.get("steps_scale", 1.0))))


def stage_batch_size(cfg: DictConfig, stage: DictConfig) -> int:
    """The stage's global batch (all devices and accumulated passes of one optimizer step together)."""
    return int(stage.batch_size or cfg.data.batch_size)


def stage_plan(cfg: DictConfig, stage: DictConfig) -> BatchPlan:
    """How the stage's global batch splits over trainer.devices x trainer.num_nodes and accumulated passes."""
    batch = stage_batch_size(cfg, stage)
    pairs = bool(stage.get("paired_batch"))
    if pairs and batch % 2:
        raise VistaError(
            f"the {stage.name} batch size {batch} is odd; in-batch pairing needs an even batch",
            f"set the stage's batch_size (e.g. stage1.batch_size, or data.batch_size) to an even number, e.g. {batch + 1}",
        )
    return plan_batch(
        batch,
        world_size(cfg.trainer),
        cfg.data.get("max_per_device_batch"),
        even=pairs,
        what=f"the {stage.name} batch (stage.batch_size or data.batch_size)",
    )


def stage_module_class(stage: DictConfig):
    """The stage's LightningModule class (a StageModule subclass), found before anything is built: a stage
    without one, or a name that does not import, fails here."""
    from vista_exp.plugins import located, subclass_of
    from vista_exp.stages.base import StageModule

    target = OmegaConf.select(stage, "module._target_")
    if not target:
        raise VistaError(
            f"stage {stage.get('name')!r} declares no module._target_ (its LightningModule)",
            "pick a stage of conf/stage/ (sft, co_sft, track_dpo, distill), or give yours a module: {_target_: ...}",
        )
    return located(target, "module._target_", "a StageModule subclass", "vista_exp.stages.SFTModule", subclass_of(StageModule))


def parse_shard(spec) -> tuple[int, int] | None:
    """eval.shard "i/n" -> (i, n), 0 <= i < n; None = every episode."""
    if spec in (None, ""):
        return None
    try:
        i, n = (int(x) for x in str(spec).split("/"))
    except ValueError:
        raise VistaError(f"eval.shard={spec!r} is not i/n", "write the shard as i/n, e.g. eval.shard=0/4 (shards 0..3 of 4)") from None
    if not 0 <= i < n:
        raise VistaError(f"eval.shard={spec} has no shard {i} among {n}", f"use 0/{n} .. {n - 1}/{n}")
    return i, n


def render_size(info: dict, requested) -> int:
    """The image size to render at: the training store's (recorded with the policy). eval.render_size may only
    confirm it; a policy saved without it falls back to eval.render_size or 128."""
    trained = info.get("render_size")
    if requested and trained and int(requested) != int(trained):
        raise VistaError(
            f"eval.render_size={requested} but the policy was trained on {trained}-px frames",
            f"drop eval.render_size (the policy's {trained} px is used), or train on a {requested}-px store",
        )
    return int(trained or requested or 128)


def base_path(cfg: DictConfig) -> str | None:
    """model.path: where a policy's released base snapshot is now (vista-run: the one it trained from); None =
    where the policy's policy.json says."""
    path = OmegaConf.select(cfg, "model.path")
    return None if path is None else str(path)


def eval_device(name: str) -> str:
    """eval.device: auto = cuda when available (the policy runs once, in the evaluating process)."""
    import torch  # here: validate and vista-report read this module without needing torch

    return ("cuda" if torch.cuda.is_available() else "cpu") if name == "auto" else name
