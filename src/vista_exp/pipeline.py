"""`vista-run experiment=...`: Stage 0 -> Stage 1 -> Stage 2 -> evaluation, with every stage a reusable artifact.

A stage's artifact folder is named by a hash of everything that determines its weights: the stage's
resolved config, the model, head, data and prompts, the steps and batch size it trains with, the track
settings it reads, and its parent's hash. So in a sweep

    vista-run -m experiment=metaworld_vista stage2.gamma=0.01,0.1,1 distill_loss=cosine,l2 eval.execute_horizon=4,8

Stage 0 and Stage 1 are trained once, Stage 2 once per (gamma, loss), and each of the 12 jobs only
evaluates. An artifact is trained into a temporary folder whose completion marker is written last, then
renamed; a file lock makes a parallel job that needs the same artifact wait instead of training it twice.
Each job writes results.json (with `success_rate`) and pipeline.json into its own Hydra job folder.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import time
from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from vista_exp.cli import hydra_command
from vista_exp.errors import VistaError
from vista_exp.fileio import atomic_path, read_json, write_json
from vista_exp.train import (
    NEEDS_PARENT,
    NEEDS_TRACKS,
    stage_batch_size,
    stage_head,
    stage_steps,
    train_stage,
)

MARKER = "COMPLETE"
NOT_WEIGHTS = {"data": ("num_workers", "val_batch_size", "batch_size"), "tracks": ("workers", "previews")}
TRAINER_KEYS = ("accelerator", "precision", "gradient_clip_val")


def _plain(node) -> object:
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def stage_record(cfg: DictConfig, key: str, parent_hash: str | None) -> dict:
    """Everything that determines the weights of stage `key` (a config key such as stage1)."""
    stage = cfg[key]
    record = {
        "stage": {k: v for k, v in _plain(stage).items() if k not in ("parent", "head")},
        "model": _plain(cfg.model), "head": _plain(stage_head(cfg, stage)), "horizon": int(cfg.horizon), "seed": int(cfg.seed),
        "prompt": _plain(cfg.prompt),
        "data": {k: v for k, v in _plain(cfg.data).items() if k not in NOT_WEIGHTS["data"]},
        "trainer": {k: _plain(cfg.trainer[k]) for k in TRAINER_KEYS},
        "max_steps": stage_steps(cfg, stage), "batch_size": stage_batch_size(cfg, stage),
        "parent": parent_hash,
    }
    if stage.name in NEEDS_TRACKS:
        record["tracks"] = {k: v for k, v in _plain(cfg.tracks).items() if k not in NOT_WEIGHTS["tracks"]}
        record["tracker"] = _plain(cfg.tracker)
    if stage.name == "distill":
        record["distill_loss"] = cfg.distill_loss.name
    return record


def record_hash(record: dict) -> str:
    return hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode()).hexdigest()


@contextlib.contextmanager
def file_lock(path: Path, timeout: float):
    """An exclusive lock on `path` (created if missing); waits up to `timeout` seconds."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        start = time.monotonic()
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() - start > timeout:
                    raise VistaError(f"waited {timeout:.0f} s for the lock {path}", "another job holds it; wait for it, "
                                     "or remove the lock file if no job is running") from None
                time.sleep(1.0)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def is_complete(folder: Path) -> bool:
    return (folder / MARKER).exists()


def ensure_stage(cfg: DictConfig, key: str, parent: Path | None, parent_hash: str | None) -> tuple[Path, str, bool]:
    """The artifact of stage `key`: reused if complete, else trained. Returns (folder, hash, trained)."""
    record = stage_record(cfg, key, parent_hash)
    digest = record_hash(record)
    root = Path(str(cfg.pipeline.artifacts))
    folder = root / f"{key}-{cfg[key].name}-{digest[:12]}"
    if is_complete(folder):
        return folder, digest, False
    with file_lock(root / f".{folder.name}.lock", float(cfg.pipeline.lock_timeout)):
        if is_complete(folder):  # another job finished it while this one waited
            return folder, digest, False
        for stale in root.glob(f".{folder.name}.*.tmp"):  # a killed training's leftovers (the lock is ours)
            shutil.rmtree(stale, ignore_errors=True)
        L.seed_everything(cfg.seed, workers=True, verbose=False)
        print(f"training {key} ({cfg[key].name}) into {folder}")
        with atomic_path(folder, is_dir=True) as tmp:
            summary = train_stage(cfg, cfg[key], tmp, parent=parent / "policy" if parent else None)
            summary["policy"] = str(folder / "policy")  # where it will be once the folder is renamed
            write_json(tmp / "train_summary.json", summary)
            write_json(tmp / "record.json", {"hash": digest, "record": record, "summary": summary})
            (tmp / MARKER).write_text(digest + "\n")  # written last: a folder without it is not an artifact
        return folder, digest, True


def ensure_tracks(cfg: DictConfig) -> None:
    """Annotate the episode store if its track store is missing or incomplete (resumable, locked)."""
    from vista_exp.data.datamodule import open_store
    from vista_exp.tracking.annotate import TrackSettings, open_output, settings_record
    from vista_exp.tracking.annotate import run as annotate
    from vista_exp.tracking.store import episode_file

    store = open_store(cfg.data)
    root = Path(str(cfg.tracks.path))
    if (root / "meta.json").exists():
        # tracks made with other settings would train a stage whose hash names these: refuse, as annotate does
        open_output(root, settings_record(cfg, TrackSettings.from_cfg(cfg.tracks, int(cfg.horizon)), store))
    if (root / "summary.json").exists() and all(episode_file(root, store.key(e)).exists() for e in range(len(store))):
        return
    with file_lock(root.parent / f".{root.name}.lock", float(cfg.pipeline.lock_timeout)):
        annotate(cfg)


def check_stages(cfg: DictConfig) -> list[str]:
    keys = [str(k) for k in cfg.pipeline.stages]
    if not keys:
        raise VistaError("pipeline.stages is empty", "list the stages to chain, e.g. pipeline.stages=[stage0,stage1,stage2]")
    for i, key in enumerate(keys):
        if key not in cfg or not isinstance(cfg[key], DictConfig) or "name" not in cfg[key]:
            raise VistaError(f"pipeline.stages names {key!r}, which is not a stage in the config", "use stage0, stage1, stage2")
        needs = cfg[key].name in NEEDS_PARENT
        if needs and i == 0:
            raise VistaError(f"{key} ({cfg[key].name}) starts from a previous stage's policy but comes first in pipeline.stages",
                             "put Stage 0 first: pipeline.stages=[stage0,stage1,stage2]")
        if not needs and i > 0:
            raise VistaError(f"{key} ({cfg[key].name}) trains from scratch, so it cannot follow another stage",
                             "chain sft -> track_dpo -> distill")
    return keys


def run(cfg: DictConfig) -> dict:
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    keys = check_stages(cfg)
    job = Path(str(cfg.output_dir))
    if any(cfg[k].name in NEEDS_TRACKS for k in keys):
        ensure_tracks(cfg)
    parent, parent_hash, steps = None, None, []
    for key in keys:
        parent, parent_hash, trained = ensure_stage(cfg, key, parent, parent_hash)
        steps.append({"stage": key, "name": cfg[key].name, "artifact": str(parent), "hash": parent_hash, "trained": trained})
        print(f"{key} ({cfg[key].name}): {'trained' if trained else 'reused'} {parent}")
    info = {"stages": steps, "policy": str(parent / "policy"),
            "settings": {"experiment": cfg.run_name, "horizon": int(cfg.horizon),
                         "head": stage_head(cfg, cfg[keys[-1]]).name,
                         "gamma": float(cfg.stage2.gamma) if "stage2" in keys else None,
                         "distill_loss": cfg.distill_loss.name if "stage2" in keys else None,
                         "execute_horizon": int(cfg.eval.execute_horizon), "data": cfg.data.name}}
    write_json(job / "pipeline.json", info)
    if not cfg.pipeline.evaluate:
        return info
    from vista_exp.evaluate import run as evaluate

    report = evaluate(OmegaConf.create({"policy": info["policy"], "eval": _plain(cfg.eval), "output_dir": str(job)}))
    report.update({"pipeline": info})
    write_json(job / "results.json", report)
    return report


def trained_counts(artifacts: str | os.PathLike) -> dict[str, int]:
    """How many artifacts of each stage key the store holds (each was trained exactly once)."""
    counts: dict[str, int] = {}
    for folder in Path(artifacts).iterdir():
        if folder.is_dir() and is_complete(folder):
            key = folder.name.split("-", 1)[0]
            counts[key] = counts.get(key, 0) + 1
    return counts


def artifact_record(folder: str | os.PathLike) -> dict:
    return read_json(Path(folder) / "record.json")


main = hydra_command("config", run)


if __name__ == "__main__":
    main()
