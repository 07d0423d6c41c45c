"""`vista-train`: train one stage of VISTA from a Hydra config (`python -m vista_exp.train`)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
from pathlib import Path

import lightning as L
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from vista_exp.actions import Normalizer
from vista_exp.cli import hydra_command
from vista_exp.data.datamodule import InstructionDataModule, open_store
from vista_exp.data.prompts import PromptTemplate
from vista_exp.errors import VistaError
from vista_exp.fileio import write_json
from vista_exp.models import build_tokenizer, build_vla, save_policy
from vista_exp.stages import SFTModule


def prompts(cfg: DictConfig) -> tuple[PromptTemplate, PromptTemplate]:
    """(instruction, track) templates; both are in the vocabulary from Stage 0 on."""
    return (PromptTemplate(str(cfg.prompt.instruction), str(cfg.prompt.wrapper)),
            PromptTemplate(str(cfg.prompt.track), str(cfg.prompt.wrapper)))


def build_loggers(cfg: DictConfig, out: Path) -> list:
    loggers = []
    if cfg.logger.csv.enabled:
        loggers.append(L.pytorch.loggers.CSVLogger(save_dir=str(out), name="csv", version=""))
    if cfg.logger.wandb.enabled:
        os.environ.setdefault("WANDB_SILENT", "true")
        loggers.append(L.pytorch.loggers.WandbLogger(project=cfg.logger.wandb.project, save_dir=str(out),
                                                     mode=cfg.logger.wandb.mode, name=out.name,
                                                     config=OmegaConf.to_container(cfg, resolve=True)))
    return loggers


def build_trainer(cfg: DictConfig, out: Path) -> L.Trainer:
    t = cfg.trainer
    callbacks = [L.pytorch.callbacks.RichProgressBar()] if t.progress_bar == "rich" else []
    return L.Trainer(accelerator=t.accelerator, devices=t.devices, precision=t.precision, max_steps=t.max_steps,
                     val_check_interval=t.val_check_interval, check_val_every_n_epoch=None,
                     limit_val_batches=t.limit_val_batches, log_every_n_steps=t.log_every_n_steps,
                     gradient_clip_val=t.gradient_clip_val, enable_checkpointing=t.enable_checkpointing,
                     enable_progress_bar=t.progress_bar != "none", callbacks=callbacks,
                     logger=build_loggers(cfg, out) or False, default_root_dir=str(out),
                     enable_model_summary=False)


def setup(cfg: DictConfig):
    """Everything that can fail on bad input, before anything is trained or written."""
    instruction, track = prompts(cfg)
    store = open_store(cfg.data)
    normalizer = Normalizer(store.stats(), list(cfg.data.action_norm_mask))
    tokenizer = build_tokenizer(store.instructions(), [instruction, track], cfg.horizon, cfg.head.n_bins,
                                cfg.model.vocab_size)
    vla = build_vla(cfg.model, cfg.head, tokenizer, normalizer, cfg.horizon, instruction)
    dm = InstructionDataModule(store, vla.sample_builder(bool(cfg.data.augment)), instruction, cfg.data.camera,
                               cfg.data.batch_size, cfg.data.num_workers, cfg.data.val_fraction, cfg.seed,
                               cfg.data.val_batch_size)
    if cfg.stage.name != "sft":
        raise VistaError(f"stage={cfg.stage.name} is not available in vista-train", "use stage=sft")
    module = SFTModule(vla, cfg.stage.lr, cfg.stage.weight_decay, cfg.stage.val_decode, schedule=cfg.stage.schedule,
                       warmup_steps=cfg.stage.warmup_steps, min_lr_ratio=cfg.stage.min_lr_ratio)
    return vla, dm, module


def run(cfg: DictConfig) -> dict:
    out = Path(cfg.output_dir)
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    try:
        vla, dm, module = setup(cfg)
    except VistaError:
        # nothing was trained: leave no job folder behind that looks like a run
        if HydraConfig.initialized() and out.exists():
            shutil.rmtree(out, ignore_errors=True)
            with contextlib.suppress(OSError):
                out.parent.rmdir()  # the date folder, if this run was its only job
        raise
    trainer = build_trainer(cfg, out)
    start = time.perf_counter()
    trainer.fit(module, dm)
    seconds = time.perf_counter() - start
    data_info = {"name": cfg.data.name, "suite": cfg.data.get("suite"), "tasks": OmegaConf.to_container(cfg.data.tasks) if cfg.data.get("tasks") else None,
                 "render_size": cfg.data.get("render_size") or dm.store.meta.get("image_size"),
                 "gripper": dm.store.meta.get("gripper", "env"), "store": str(dm.store.root)}
    policy = save_policy(vla, out / "policy", cfg.model, cfg.head, cfg, data=data_info)
    summary = {"stage": cfg.stage.name, "policy": str(policy), "steps": trainer.global_step,
               "train_seconds": round(seconds, 2),
               "samples_per_second": round(trainer.global_step * cfg.data.batch_size / max(seconds, 1e-9), 2),
               "metrics": {k: float(v) for k, v in trainer.callback_metrics.items()}}
    write_json(out / "train_summary.json", summary)
    print(json.dumps(summary["metrics"], indent=1))
    return summary


main = hydra_command("config", run)


if __name__ == "__main__":
    main()
