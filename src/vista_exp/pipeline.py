"""`vista-run experiment=...`: Stage 0 -> Stage 1 -> Stage 2 -> evaluation, with every stage a reusable artifact.

A stage's artifact folder is named by a hash of everything that determines its weights: the stage's
resolved config, the model, head and prompts, the data's settings and a fingerprint of its content (not
its path), the steps, the global batch and how it splits (world size, per-device batch, accumulation), the
track settings it reads, ARTIFACT_VERSION and its parent's hash. So in a sweep

    vista-run -m experiment=metaworld_vista stage2.gamma=0.01,0.1,1 distill_loss=cosine,l2 eval.execute_horizon=4,8

Stage 0 and Stage 1 are trained once, Stage 2 once per (gamma, loss), and each of the 12 jobs only
evaluates. This module keeps the order of the stages and what decides each one's weights; the store that
builds, locks, resumes and reuses artifacts (with the ranks of a multi-process job) is artifacts.py.
Each job writes results.json (with `success_rate`) and pipeline.json into its own Hydra job folder.
"""

from __future__ import annotations

import os
import shutil
import uuid
from pathlib import Path

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from vista_exp.artifacts import ArtifactStore, record_hash
from vista_exp.checkpointing import UntrustedCheckpoint, checkpoint_path
from vista_exp.cli import hydra_command
from vista_exp.distributed import RankChannel, devices_per_node, launched_externally, rank_from_env, world_size
from vista_exp.errors import DiskFull, VistaError
from vista_exp.fileio import read_json, remove_path, write_json
from vista_exp.locks import shared_lock
from vista_exp.planning import stage_head, stage_plan, stage_steps
from vista_exp.snapshots import snapshot_fingerprint
from vista_exp.train import train_stage

# bumped whenever the same record would train different weights: an artifact of another version is never reused
ARTIFACT_VERSION = 4
# keys that do not change the weights: where things are, how fast they load, the validation batch
NOT_WEIGHTS = {
    "data": ("path", "num_workers", "val_batch_size", "batch_size", "max_per_device_batch"),
    "tracks": ("path", "workers", "previews"),
    "model": ("gradient_checkpointing", "path"),
}
TRAINER_KEYS = ("accelerator", "precision", "gradient_clip_val", "strategy")


def _plain(node) -> object:
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def stage_record(cfg: DictConfig, key: str, parent_hash: str | None, data_fingerprint: str | None = None) -> dict:
    """Everything that determines the weights of stage `key` (a config key such as stage1).
    data_fingerprint: the store's EpisodeStore.fingerprint() (computed here when not given)."""
    if data_fingerprint is None:
        from vista_exp.data.datamodule import open_store

        data_fingerprint = open_store(cfg.data).fingerprint()
    stage = cfg[key]
    model = {k: v for k, v in _plain(cfg.model).items() if k not in NOT_WEIGHTS["model"]}
    if cfg.model.get("path"):  # a released checkpoint: its weights are named by where they came from, not where they are
        model["checkpoint"] = snapshot_fingerprint(Path(str(cfg.model.path)))
    record = {
        "version": ARTIFACT_VERSION,
        # checkpoint_every decides how often the stage is saved on the way, not its weights
        "stage": {k: v for k, v in _plain(stage).items() if k not in ("parent", "head", "checkpoint_every")},
        "model": model,
        "head": _plain(stage_head(cfg, stage)),
        "horizon": int(cfg.horizon),
        "seed": int(cfg.seed),
        "prompt": _plain(cfg.prompt),
        "data": {k: v for k, v in _plain(cfg.data).items() if k not in NOT_WEIGHTS["data"]},
        "data_fingerprint": data_fingerprint,
        "trainer": {k: _plain(cfg.trainer.get(k)) for k in TRAINER_KEYS},
        # epochs: the step count follows from the store (in the hash through its fingerprint)
        **({"epochs": float(stage.epochs)} if stage.get("epochs") else {"max_steps": stage_steps(cfg, stage)}),
        "batch": stage_plan(cfg, stage).record(),
        "parent": parent_hash,
    }
    if stage.needs_tracks:
        record["tracks"] = {k: v for k, v in _plain(cfg.tracks).items() if k not in NOT_WEIGHTS["tracks"]}
        record["tracker"] = _plain(cfg.tracker)
    return record


def ensure_stage(
    cfg: DictConfig,
    key: str,
    parent: Path | None,
    parent_hash: str | None,
    ranks: RankChannel | None = None,
    data_fingerprint: str | None = None,
) -> tuple[Path, str, bool]:
    """The artifact of stage `key`: reused if complete, else trained (artifacts.ArtifactStore). Returns (folder,
    hash, trained). ranks: the channel of a multi-process job (None = one process); only rank 0 writes."""
    record = stage_record(cfg, key, parent_hash, data_fingerprint)
    digest = record_hash(record)
    store = ArtifactStore(Path(str(cfg.pipeline.artifacts)), float(cfg.pipeline.lock_timeout))
    name = f"{key}-{cfg[key].name}-{digest[:12]}"
    parent_policy = parent / "policy" if parent else None

    def may_train() -> None:
        if not cfg.pipeline.train:
            raise VistaError(
                f"{key} ({cfg[key].name}) has no finished artifact {name} in {store.root}, and pipeline.train=false",
                "run the same command with pipeline.train=true (on a training machine) first, "
                "or check that this job's settings match the ones that were trained",
            )

    def train(staging: Path) -> None:
        L.seed_everything(cfg.seed, workers=True, verbose=False)
        resuming = checkpoint_path(staging).exists()
        print(f"{'resuming' if resuming else 'training'} {key} ({cfg[key].name}) into {store.root / name}")
        staging.mkdir(parents=True, exist_ok=True)
        try:
            summary = train_stage(cfg, cfg[key], staging, parent=parent_policy)
        except UntrustedCheckpoint:  # not ours: it stays, with its folder, for its owner to inspect
            raise
        except DiskFull:  # the last whole checkpoint is the resume point once space is freed
            raise
        except VistaError:  # bad input, a diverged run: nothing there is worth resuming
            remove_path(staging)
            raise
        # a kill, SIGTERM or Ctrl-C above leaves the staging folder and its checkpoint for the next run
        summary["policy"] = str(store.root / name / "policy")  # where it will be once the folder is renamed
        write_json(staging / "train_summary.json", summary)
        write_json(staging / "record.json", {"hash": digest, "record": record, "summary": summary})

    def follow(staging: Path) -> None:  # a rank > 0 trains beside rank 0, resuming from rank 0's checkpoint
        train_stage(cfg, cfg[key], ranks.folder / f"rank{ranks.rank}-{key}", parent=parent_policy, checkpoints_in=staging)

    folder, trained = store.ensure(name, digest, train, "artifact", may_build=may_train, ranks=ranks, key=key, follow=follow)
    return folder, digest, trained


def lora_label(lora: DictConfig) -> str:
    """all_linear; lm_only for a target regex over the language model's layers (conf/model/lora/lm_only.yaml);
    any other regex as written."""
    target = str(lora.target_modules)
    return "lm_only" if target.startswith(".*language_model") else target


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
    with shared_lock(root.parent / f".{root.name}.lock", float(cfg.pipeline.lock_timeout), f"the track store {root}"):
        annotate(cfg)


# evaluation settings that change how fast episodes run, not what they are (any slot count gives the same episodes)
NOT_RESULTS = ("num_envs", "batch_size", "video_failures")


def ensure_evaluation(cfg: DictConfig, policy: str, policy_hash: str) -> dict:
    """The evaluation of the policy artifact `policy_hash` under cfg.eval, as an artifact of its own
    (<artifacts>/eval-<hash>/): reused when finished (a sweep over Stage 2 settings re-evaluates only the new
    policies), resumed from its episodes file when a run was cut off, locked while it runs."""
    from vista_exp.evaluate import run as evaluate

    settings = {k: v for k, v in _plain(cfg.eval).items() if k not in NOT_RESULTS}
    digest = record_hash({"version": ARTIFACT_VERSION, "policy": policy_hash, "eval": settings})
    store = ArtifactStore(Path(str(cfg.pipeline.artifacts)), float(cfg.pipeline.lock_timeout))

    def run_evaluation(folder: Path) -> None:
        model = {"path": cfg.model.get("path")}  # where the policy's released base is (not in the hash: its fingerprint is checked)
        evaluate(OmegaConf.create({"policy": policy, "eval": _plain(cfg.eval), "model": model, "output_dir": str(folder)}))

    # evaluated in place: its episodes file survives a kill, and the next run resumes it
    folder, ran = store.ensure(f"eval-{digest[:12]}", digest, run_evaluation, "evaluation", staged=False)
    reused = not ran
    print(f"evaluation: {'reused ' if reused else ''}{folder}")
    report = read_json(folder / "results.json")
    report.update({"evaluation": str(folder), "evaluation_reused": reused})
    return report


def check_stages(cfg: DictConfig) -> list[str]:
    keys = [str(k) for k in cfg.pipeline.stages]
    if not keys:
        raise VistaError("pipeline.stages is empty", "list the stages to chain, e.g. pipeline.stages=[stage0,stage1,stage2]")
    for i, key in enumerate(keys):
        if key not in cfg or not isinstance(cfg[key], DictConfig) or "name" not in cfg[key]:
            raise VistaError(f"pipeline.stages names {key!r}, which is not a stage in the config", "use stage0, stage1, stage2")
        needs = bool(cfg[key].get("needs_parent"))
        if needs and i == 0:
            raise VistaError(
                f"{key} ({cfg[key].name}) starts from a previous stage's policy but comes first in pipeline.stages",
                "put Stage 0 first: pipeline.stages=[stage0,stage1,stage2]",
            )
        if not needs and i > 0:
            raise VistaError(
                f"{key} ({cfg[key].name}) trains from scratch, so it cannot follow another stage", "chain sft -> track_dpo -> distill"
            )
    return keys


def rank_channel(cfg: DictConfig, job: Path) -> RankChannel | None:
    """The channel between the processes of a multi-device job, or None when one process runs the pipeline
    (one device, or ddp_spawn, whose workers exist only inside trainer.fit)."""
    world = world_size(cfg.trainer)
    if world == 1 or str(cfg.trainer.get("strategy") or "auto") == "ddp_spawn":
        return None
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN and not launched_externally():
        raise VistaError(
            f"a multirun with {world} devices per job and trainer.strategy={cfg.trainer.get('strategy', 'auto')}: "
            "Lightning would re-run the whole command for every extra rank, and so relaunch the sweep in each",
            "in a multirun use trainer.strategy=ddp_spawn, or a launcher that starts one task per device "
            f"(hydra/launcher=slurm hydra.launcher.tasks_per_node={devices_per_node(cfg.trainer)}); "
            "without -m, trainer.strategy=ddp works",
        )
    rank = rank_from_env(devices_per_node(cfg.trainer))
    if rank == 0 and not launched_externally():
        os.environ.setdefault("VISTA_RUN_ID", uuid.uuid4().hex[:12])  # the ranks Lightning starts inherit it
    return RankChannel(job, rank, world, float(cfg.pipeline.lock_timeout))


def run(cfg: DictConfig) -> dict:
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    keys = check_stages(cfg)
    job = Path(str(cfg.output_dir))
    ranks = rank_channel(cfg, job)
    try:
        return run_stages(cfg, keys, job, ranks)
    except BaseException as err:
        if ranks is not None and ranks.is_zero:
            ranks.abort(str(err) or type(err).__name__)
            # the other ranks stop too (they read abort.json, or the same SIGTERM stopped them at the same step):
            # once they have, nothing of this run's channel is left for a re-run to trip over
            ranks.close(others_started=launched_externally() or ranks.trained, wait=30.0)
        elif ranks is not None:
            ranks.done()
        raise


def run_stages(cfg: DictConfig, keys: list[str], job: Path, ranks: RankChannel | None) -> dict:
    from vista_exp.data.datamodule import open_store

    zero = ranks is None or ranks.is_zero
    if zero and any(cfg[k].needs_tracks for k in keys):
        ensure_tracks(cfg)  # before rank 0's first decision, which the other ranks wait for
    fingerprint = open_store(cfg.data).fingerprint()
    parent, parent_hash, steps = None, None, []
    for key in keys:
        parent, parent_hash, trained = ensure_stage(cfg, key, parent, parent_hash, ranks, fingerprint)
        steps.append({"stage": key, "name": cfg[key].name, "artifact": str(parent), "hash": parent_hash, "trained": trained})
        if zero:
            print(f"{key} ({cfg[key].name}): {'trained' if trained else 'reused'} {parent}")
    if not zero:
        ranks.done()
        return {"stages": steps, "rank": ranks.rank}  # rank 0 writes the job's files and evaluates
    info = {
        "stages": steps,
        "policy": str(parent / "policy"),
        "settings": {
            "experiment": cfg.run_name,
            "horizon": int(cfg.horizon),
            "head": stage_head(cfg, cfg[keys[-1]]).name,
            # the study's axes, read from the stages that have them (the distillation stage's module)
            "gamma": next((float(cfg[k].module.gamma) for k in keys if "gamma" in cfg[k].module), None),
            "distill_loss": next((str(cfg[k].module.distill) for k in keys if "distill" in cfg[k].module), None),
            "execute_horizon": int(cfg.eval.execute_horizon),
            "data": cfg.data.name,
            # what a multi-seed study groups and pairs runs by (vista-report's study tables)
            "seed": int(cfg.seed),
            "tracker": cfg.tracker.name if any(cfg[k].needs_tracks for k in keys) else None,
            "stage1_lora": lora_label(cfg.stage1.lora) if "stage1" in keys else None,
        },
    }
    write_json(job / "pipeline.json", info)
    if cfg.pipeline.evaluate:
        report = ensure_evaluation(cfg, info["policy"], parent_hash)
        report.update({"pipeline": info})
        write_json(job / "results.json", report)
        shutil.copyfile(Path(report["evaluation"]) / "results.md", job / "results.md")
        info = report
    if ranks is not None:
        ranks.close(others_started=launched_externally() or ranks.trained)
    return info


def trained_counts(artifacts: str | os.PathLike) -> dict[str, int]:
    """How many artifacts of each stage key the store holds (each was trained exactly once)."""
    return ArtifactStore(artifacts, 0).count("stage")


def evaluation_count(artifacts: str | os.PathLike) -> int:
    """How many finished evaluations the store holds (each was run exactly once)."""
    return ArtifactStore(artifacts, 0).count("eval-").get("eval", 0)


def artifact_record(folder: str | os.PathLike) -> dict:
    return read_json(Path(folder) / "record.json")


main = hydra_command("run", run, "run")


if __name__ == "__main__":
    main()
