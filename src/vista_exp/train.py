"""`vista-train`: train one stage of VISTA from a Hydra config (`python -m vista_exp.train`)."""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import NoReturn

import lightning as L
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from vista_exp.actions.normalizer import Normalizer
from vista_exp.cli import hydra_command
from vista_exp.data.datamodule import StagePrompts, TrackView, open_store
from vista_exp.data.prompts import PromptTemplate
from vista_exp.distributed import BatchPlan, devices_per_node, rank_from_env
from vista_exp.errors import VistaError
from vista_exp.fileio import remove_path, write_json
from vista_exp.models import build_tokenizer, build_vla, save_policy
from vista_exp.planning import stage_head, stage_module_class, stage_plan, stage_steps
from vista_exp.stages.base import StageModule


def prompts(cfg: DictConfig) -> StagePrompts:
    """(instruction, track) templates; both are in the vocabulary from Stage 0 on."""
    return StagePrompts(
        PromptTemplate(str(cfg.prompt.instruction), str(cfg.prompt.wrapper)),
        PromptTemplate(str(cfg.prompt.track), str(cfg.prompt.wrapper)),
    )


def build_loggers(cfg: DictConfig, out: Path) -> list:
    loggers = []
    if cfg.logger.csv.enabled:
        loggers.append(
            L.pytorch.loggers.CSVLogger(
                save_dir=str(out), name="csv", version="", flush_logs_every_n_steps=int(cfg.logger.csv.get("flush_every_n_steps") or 100)
            )
        )
    if cfg.logger.wandb.enabled:
        os.environ.setdefault("WANDB_SILENT", "true")
        loggers.append(
            L.pytorch.loggers.WandbLogger(
                project=cfg.logger.wandb.project,
                save_dir=str(out),
                mode=cfg.logger.wandb.mode,
                name=out.name,
                config=OmegaConf.to_container(cfg, resolve=True),
            )
        )
    return loggers


def build_trainer(
    cfg: DictConfig, out: Path, max_steps: int | None = None, extra_callbacks: list | None = None, plan: BatchPlan | None = None
) -> L.Trainer:
    """plan: the stage's batch plan (its accumulation is passed on)."""
    from vista_exp.strategies import build_strategy

    t = cfg.trainer
    callbacks = ([L.pytorch.callbacks.RichProgressBar()] if t.progress_bar == "rich" else []) + list(extra_callbacks or [])
    return L.Trainer(
        accelerator=t.accelerator,
        devices=t.devices,
        num_nodes=int(t.get("num_nodes") or 1),
        strategy=build_strategy(t),
        precision=t.precision,
        accumulate_grad_batches=plan.accumulation if plan else 1,
        # the global-batch sampler already gives each rank its share (data/batching.py)
        use_distributed_sampler=False,
        max_steps=int(max_steps or t.max_steps),
        # a stage shorter than the interval still validates once, at its end
        val_check_interval=min(int(t.val_check_interval), int(max_steps or t.max_steps)),
        check_val_every_n_epoch=None,
        limit_val_batches=t.limit_val_batches,
        num_sanity_val_steps=int(t.get("num_sanity_val_steps", 2)),
        log_every_n_steps=t.log_every_n_steps,
        gradient_clip_val=t.gradient_clip_val,
        enable_checkpointing=t.enable_checkpointing,
        enable_progress_bar=t.progress_bar != "none",
        callbacks=callbacks,
        logger=build_loggers(cfg, out) or False,
        default_root_dir=str(out),
        enable_model_summary=False,
        profiler=fit_profiler(t.get("profiler"), out),
    )


def fit_profiler(name: str | None, out: Path):
    """Lightning's profiler for trainer.profiler (validate.py has refused any other name), its report written to
    out/fit-profile.txt (beside the stage's summary): simple = seconds per hook (forward, backward, optimizer step,
    waiting for data, validation, each callback), advanced = a cProfile of each hook; None = off."""
    if name is None:
        return None
    from lightning.pytorch.profilers import AdvancedProfiler, SimpleProfiler

    return {"simple": SimpleProfiler, "advanced": AdvancedProfiler}[name](dirpath=str(out), filename="profile")


def open_tracks(cfg: DictConfig, store):
    from vista_exp.tracking.store import TrackStore

    return TrackStore(str(cfg.tracks.path), store)


def build_datamodule(cfg: DictConfig, stage: DictConfig, vla, store):
    """The DataModule the stage's YAML names (stage.datamodule._target_), over one split of the store."""
    d = cfg.data
    plan = stage_plan(cfg, stage)
    view = None
    if stage.needs_tracks:
        t = cfg.tracks
        view = TrackView(open_tracks(cfg, store), str(t.on_empty), int(t.line_width), float(t.arrow_tip))
    make = instantiate(stage.datamodule, _partial_=True)
    return make(
        store,
        vla.sample_builder(bool(d.augment)),
        prompts(cfg),
        d.camera,
        plan.global_batch,
        view,
        num_workers=d.num_workers,
        val_fraction=d.val_fraction,
        seed=cfg.seed,
        val_batch_size=d.val_batch_size or plan.per_device,
        plan=plan,
        rank=rank_from_env(devices_per_node(cfg.trainer)),
    )


def build_module(stage: DictConfig, vla) -> StageModule:
    """The LightningModule the stage's YAML names (stage.module._target_), built with the VLA and its keys."""
    return instantiate(stage.module, _partial_=True)(vla)


def setup_stage(cfg: DictConfig, stage: DictConfig, parent: str | Path | None = None):
    """(vla, datamodule, module) for one stage; everything that can fail on bad input fails here."""
    from vista_exp.models.policy import load_policy

    module_class = stage_module_class(stage)
    store = open_store(cfg.data)
    store_render(cfg.data, store)  # a render size that contradicts the store fails here, before any training
    head = stage_head(cfg, stage)
    if module_class.heads is not None and head.name not in module_class.heads:
        raise VistaError(
            f"stage {stage.name} ({module_class.__name__}) trains the {' or '.join(module_class.heads)} head, not {head.name}",
            f"set the stage's head to {module_class.heads[0]} (e.g. head@stage1.head={module_class.heads[0]} on the command line)",
        )
    parent = parent or stage.get("parent")
    if stage.needs_parent:
        if not parent:
            raise VistaError(
                f"stage {stage.name} starts from the previous stage's policy, and none was given",
                "run the pipeline (`vista-run experiment=...`, which trains Stage 0 first), or train Stage 0 with "
                "`vista-train stage=sft` and pass its folder: stage.parent=<job folder>/policy",
            )
        if not (Path(str(parent)) / "policy.json").exists():
            raise VistaError(
                f"stage {stage.name} needs the previous stage's policy at '{parent}', and there is none",
                "train the previous stage first (`vista-run` does it) or fix stage.parent",
            )
        vla = load_policy(parent, base_path=cfg.model.get("path"))
        vla.new_adapter(stage.lora)
        if head.name != vla.head.name:  # VISTA-OFT: a continuous student on the discrete Stage 1 weights
            vla.set_head(head)
        vla.train()
    else:
        instruction, track = prompts(cfg)
        normalizer = Normalizer(store.stats(), list(cfg.data.action_norm_mask))
        tokenizer = build_tokenizer(cfg.model, store.instructions(), [instruction, track], cfg.horizon, cfg.head.n_bins)
        vla = build_vla(cfg.model, head, tokenizer, normalizer, cfg.horizon, instruction)
    from vista_exp.models.policy import set_gradient_checkpointing

    set_gradient_checkpointing(vla, bool(cfg.model.get("gradient_checkpointing")))
    dm = build_datamodule(cfg, stage, vla, store)
    return vla, dm, build_module(stage, vla)


def setup(cfg: DictConfig):
    """vista-train's stage (cfg.stage)."""
    return setup_stage(cfg, cfg.stage)


def vc_callbacks(cfg: DictConfig, stage: DictConfig, vla, dm) -> list:
    """The visual-conditioning callback on a fixed set of frames in the stage's own view (Figure 4A: Stages 0
    and 2 on plain images, Stage 1 on track images); none for a head without action tokens (OFT), which has no
    token distribution."""
    from vista_exp.stages.visual_conditioning import VisualConditioningCallback, fixed_frames

    if not cfg.vc.enabled or not vla.head.tokens:
        return []
    dm.setup()
    dataset = dm.val_set if dm.val_set is not None else dm.train_set
    view = str(stage.vc_view)
    return [
        VisualConditioningCallback(
            fixed_frames(dataset, int(cfg.vc.frames)), view, cfg.vc.every_n_val, cfg.vc.seed, cfg.vc.greedy, str(cfg.vc.support)
        )
    ]


def task_list(data: DictConfig) -> list[str] | None:
    """data.tasks as task names (ids resolved against the suite), or None for every task."""
    if not data.get("tasks"):
        return None
    tasks = OmegaConf.to_container(data.tasks)
    if not data.get("suite") or not data.get("env"):
        return [str(t) for t in tasks]
    from vista_exp.envs import resolve_tasks

    return resolve_tasks(str(data.env), str(data.suite), tasks)


def store_render(data: DictConfig, store) -> dict:
    """How the store's frames were rendered: {"render_size": side in px, "fast_render": bool}. Evaluation renders
    the same way, so data.render_size may only confirm the store's size."""
    size = int(store.meta.get("image_size") or store.frame(0).shape[0])
    if data.get("render_size") and int(data.render_size) != size:
        raise VistaError(
            f"data.render_size={data.render_size} but the store at '{store.root}' holds {size}-px frames",
            f"set data.render_size={size} (or null), or point data.path at a {data.render_size}-px store",
        )
    # a store that does not say (vista-synthetic's: no simulator drew it) counts as vista-demos' fast rendering
    return {"render_size": size, "fast_render": bool(store.meta.get("fast_render", True))}


def data_info(cfg: DictConfig, store) -> dict:
    """What evaluation must know about the training data: the suite and tasks, how the frames were rendered,
    whether training augmented them (then evaluation centre-crops), the gripper convention."""
    return {
        "name": cfg.data.name,
        "env": cfg.data.get("env"),
        "suite": cfg.data.get("suite"),
        "tasks": task_list(cfg.data),
        **store_render(cfg.data, store),
        "augment": bool(cfg.data.augment),
        "gripper": store.meta.get("gripper", "env"),
        "store": str(store.root),
    }


def trains_on_cuda(cfg: DictConfig) -> bool:
    return torch.cuda.is_available() and cfg.trainer.accelerator in ("gpu", "cuda", "auto")


def check_memory(cfg: DictConfig, stage: DictConfig, vla, dm, module: StageModule):
    """Print the stage's memory estimate per device and refuse a run that cannot fit the device (models/memory.py);
    the estimate is returned (a MemoryEstimate)."""
    import psutil

    from vista_exp.models.memory import GB, estimate

    dm.setup()
    sample = dm.train_set[0]
    sample = sample if "input_ids" in sample else sample["plain"]
    lora = stage.get("lora") if stage.needs_parent else cfg.model.get("lora")
    base = vla.llava
    weights = next(base.parameters()).dtype
    precision = str(cfg.trainer.precision)
    activations = torch.bfloat16 if "bf16" in precision else torch.float16 if "16" in precision else weights
    per_device = stage_plan(cfg, stage).per_device
    checkpointing = bool(cfg.model.get("gradient_checkpointing"))
    tokens, images = module.activation_load(len(sample["input_ids"]))
    e = estimate(base, 1, per_device, tokens, lora, weights, activations, checkpointing, images)
    if trains_on_cuda(cfg):
        where, capacity = torch.cuda.get_device_name(0), torch.cuda.get_device_properties(0).total_memory
    else:
        where, capacity = "this machine's RAM", psutil.virtual_memory().total
    print(f"{stage.name}: {e.summary()}; {where} has {capacity / GB:.1f} GiB")
    if e.total > capacity:
        raise VistaError(
            f"{stage.name} needs about {e.total / GB:.1f} GiB per device ({e.activations / GB:.1f} GiB of it "
            f"activations at a per-device batch of {per_device}), more than the {capacity / GB:.1f} GiB of {where}",
            "cap the per-device batch (data.max_per_device_batch: the rest is accumulated), add devices, train LoRA instead of every weight "
            "(model/lora=all_linear), or use bf16 (trainer.precision=bf16-mixed, model.dtype=bfloat16)",
        )
    return e


def check_finite(trained: dict[str, torch.Tensor], stage: DictConfig) -> None:
    """A stage never saves weights that went NaN or inf (a diverged run must not become a reusable artifact).
    trained: the stage's trained tensors by name (models.policy.trained_state)."""
    bad = [n for n, t in trained.items() if not torch.isfinite(t).all()]
    if bad:
        raise VistaError(
            f"{stage.name} diverged: {len(bad)} trained tensors hold NaN or inf (e.g. {bad[0]})",
            "lower the learning rate or check the loss weights; nothing was saved",
        )


def train_stage(
    cfg: DictConfig, stage: DictConfig, out: Path, parent: str | Path | None = None, checkpoints_in: Path | None = None
) -> dict:
    """Train one stage into out/ (policy/, train_summary.json, logs) and return its summary. Every rank trains;
    only global rank 0 writes (the others return the same summary without the files). The stage checkpoints
    into out/checkpoints/ (checkpoints_in/ where given: the folder rank 0 trains in) and resumes from there."""
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    from vista_exp.checkpointing import StageCheckpoints, quiet_resume_warning
    from vista_exp.models.memory import GB, PeakMemory
    from vista_exp.workers import Terminated, sigterm_interrupts

    memory = PeakMemory(trains_on_cuda(cfg))  # before the model exists
    vla, dm, module = setup_stage(cfg, stage, parent)
    estimated = check_memory(cfg, stage, vla, dm, module)
    memory.mark("setup")  # building the model (and its parent's) is not the training the estimate counts
    plan = stage_plan(cfg, stage)
    checkpoints = StageCheckpoints(checkpoints_in or out, stage.get("checkpoint_every"), plan.accumulation, str(stage.name))
    trainer = build_trainer(
        cfg, out, stage_steps(cfg, stage, len(dm.train_set)), [*vc_callbacks(cfg, stage, vla, dm), checkpoints], plan=plan
    )
    resume = checkpoints.resume_from()
    quiet_resume_warning()
    start = time.perf_counter()
    try:
        # weights_only: Lightning's own load runs no pickled code either (checkpointing.load_checkpoint)
        trainer.fit(module, dm, ckpt_path=resume, weights_only=True)
    except SIGTERMException:
        stopped_by_sigterm(trainer, stage, checkpoints, f"at step {trainer.global_step}")
    seconds = time.perf_counter() - start
    memory.mark("fit")
    checkpoints.take_spawned_progress(trainer)
    steps = trainer.global_step if checkpoints.spawned_steps is None else checkpoints.spawned_steps
    summary = {
        "stage": stage.name,
        "policy": str(out / "policy"),
        "steps": steps,
        "resumed_from_step": checkpoints.resumed_step,
        # the whole stage's training time, the runs before a resume included; this run's alone below
        "batch": plan.record(),
        "train_seconds": round(checkpoints.earlier_seconds + seconds, 2),
        "train_seconds_this_run": round(seconds, 2),
        "samples_per_second": round((steps - (checkpoints.resumed_step or 0)) * plan.global_batch / max(seconds, 1e-9), 2),
        # this rank's measured peaks beside models/memory.py's estimate (the estimate counts the model, adapter,
        # gradients, Adam and activations; the measurement, building the model and training it, from the stage's start)
        "memory": {
            "estimate_gib": {"total": round(estimated.total / GB, 3), **{k: round(v / GB, 3) for k, v in vars(estimated).items()}},
            "measured": memory.measured(),
        },
        "metrics": {**checkpoints.earlier_metrics, **{k: float(v) for k, v in trainer.callback_metrics.items()}},
    }
    if hasattr(dm.train_set, "empty_frames"):
        summary["frames_without_tracks"] = int(dm.train_set.empty_frames)
    # Lightning's SIGTERM handler ends with fit: from here a SIGTERM unwinds (the half-written policy goes) and
    # the stage stops with the last step's checkpoint, from which a re-run only writes the policy
    try:
        with sigterm_interrupts():
            save_stage(cfg, stage, out, trainer, module, vla, dm, parent, checkpoints, summary)
    except Terminated:
        stopped_by_sigterm(trainer, stage, checkpoints, f"after step {trainer.global_step}, while writing the policy")
    return summary


def stopped_by_sigterm(trainer: L.Trainer, stage: DictConfig, checkpoints, when: str) -> NoReturn:
    """The stage's last words after a SIGTERM: where it stopped and what a re-run resumes from; exit 143."""
    from vista_exp.checkpointing import requeue_if_slurm
    from vista_exp.workers import SIGTERM_EXIT

    requeued = trainer.is_global_zero and checkpoints.saved_step >= 0 and requeue_if_slurm()
    print(
        f"{stage.name}: stopped by SIGTERM {when}; {checkpoints.saved()}. "
        f"{'Requeued: the job resumes from it.' if requeued else 'Run the same command again to resume.'}",
        file=sys.stderr,
        flush=True,
    )
    raise SystemExit(SIGTERM_EXIT) from None


def save_stage(cfg, stage, out: Path, trainer, module, vla, dm, parent, checkpoints, summary: dict) -> None:
    """Rank 0 writes the trained policy and the summary, then drops the stage's resume point."""
    from vista_exp.checkpointing import kill_self

    if checkpoints.kill_at == (trainer.global_step, "policy"):
        kill_self()
    lora = stage.get("lora") if stage.needs_parent else None
    from vista_exp.models.policy import trained_state
    from vista_exp.strategies import gathered_trained_state

    gathered = gathered_trained_state(trainer.strategy, vla)  # fsdp: every rank takes part, rank 0 gets the tensors
    if trainer.is_global_zero:
        trained = trained_state(vla) if gathered is None else gathered
        check_finite(trained, stage)
        save_policy(
            vla,
            out / "policy",
            cfg.model,
            stage_head(cfg, stage),
            cfg,
            data=data_info(cfg, dm.store),
            parent=str(parent or stage.parent) if lora is not None else None,
            adapter=lora,
            state=trained,
        )
        write_json(out / "train_summary.json", summary)
        remove_path(checkpoints.path.parent)  # the stage is done: its resume point is not needed


def run(cfg: DictConfig) -> dict:
    out = Path(cfg.output_dir)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    # a VistaError from here on leaves no job folder behind (cli.hydra_command removes what this run created)
    summary = train_stage(cfg, cfg.stage, out)
    if rank_from_env(devices_per_node(cfg.trainer)) == 0:
        print(json.dumps(summary["metrics"], indent=1))
    return summary


main = hydra_command("train", run, "train")


if __name__ == "__main__":
    main()
