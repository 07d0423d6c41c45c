"""Past one device: global batches, strategies and launchers composed, config precedence, the shared-filesystem
lock under concurrent processes, a 2-process DDP run (gloo) through vista-run and a 2-process FSDP run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import clis
import pytest
import torch
from conftest import CONF
from hydra import compose, initialize_config_dir
from safetensors.torch import load_file

BIN = Path(sys.executable).parent
TRAINERS = ("cpu", "gpu", "ddp", "fsdp")
LAUNCHERS = (None, "joblib", "submitit_local", "submitit_slurm", "slurm", "slurm_cpu", "local_gpu")
PROFILES = ("smoke", "cpu", "gpu", "paper")


# ----- global batches


@pytest.mark.parametrize("world", [1, 2, 8])
def test_the_papers_global_batches_split_over_1_2_and_8_devices(world):
    from vista_exp.distributed import plan_batch

    for global_batch, even in ((128, False), (16, True), (96, False)):
        plan = plan_batch(global_batch, world, even=even)
        assert plan.per_device * plan.accumulation * world == global_batch
        assert (plan.per_device, plan.accumulation) == (global_batch // world, 1)
    capped = plan_batch(128, world, max_per_device=4)
    assert capped.per_device <= 4 and capped.per_device * capped.accumulation * world == 128
    assert plan_batch(16, 8, even=True).per_device == 2


def test_batches_that_do_not_split_are_refused_with_the_fix():
    from vista_exp.distributed import plan_batch
    from vista_exp.errors import VistaError

    with pytest.raises(VistaError, match="does not divide over 8 devices") as err:
        plan_batch(100, 8)
    assert "104" in err.value.fix
    with pytest.raises(VistaError, match="even per-device batch"):
        plan_batch(16, 16, even=True)  # one sample per device: in-batch pairs would straddle devices
    with pytest.raises(VistaError, match="even per-device batch"):
        plan_batch(12, 2, max_per_device=1, even=True)  # passes of one sample cannot hold a pair
    assert plan_batch(12, 2, max_per_device=2, even=True).accumulation == 3  # 6 per device: 3 passes of 2


def test_every_device_count_and_accumulation_sees_the_same_global_batches_and_pairs():
    from vista_exp.data.batching import GlobalBatchSampler
    from vista_exp.distributed import BatchPlan

    n, seed = 70, 3
    one = list(GlobalBatchSampler(n, BatchPlan(16, 1, 16, 1), 0, seed))
    for world, acc in ((2, 1), (4, 2), (8, 1)):
        plan = BatchPlan(16, world, 16 // world // acc, acc)
        ranks = [list(GlobalBatchSampler(n, plan, r, seed)) for r in range(world)]
        assert all(len(r) == len(one) * acc for r in ranks)
        for step, batch in enumerate(one):
            parts = [b for r in ranks for b in r[step * acc : (step + 1) * acc]]
            assert sorted(i for p in parts for i in p) == sorted(batch)
            pairs = {tuple(p[i : i + 2]) for p in parts for i in range(0, len(p), 2)}
            assert pairs == {tuple(batch[i : i + 2]) for i in range(0, 16, 2)}  # Stage 1's (b, b^1) pairs
    sampler = GlobalBatchSampler(n, BatchPlan(16, 1, 16, 1), 0, seed, passes_done=lambda: len(one))
    assert list(sampler) != one  # each epoch draws a new order


# ----- composition and precedence


def compose_job(*overrides: str, hydra_config: bool = False):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="run", overrides=list(overrides), return_hydra_config=hydra_config)


@pytest.mark.parametrize("trainer", TRAINERS)
def test_every_trainer_launcher_and_profile_composes(trainer):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):  # one search path for every composition
        check_every_launcher_and_profile(trainer)
    slurm = compose_job("hydra/launcher=slurm", hydra_config=True).hydra.launcher
    for key in ("partition", "account", "nodes", "gpus_per_node", "timeout_min", "max_num_timeout", "tasks_per_node"):
        assert key in slurm


def check_every_launcher_and_profile(trainer):
    """Every profile's stage plans on this trainer; every launcher composed on it, leaving the job's config as the
    launcher-less composition has it (a launcher is Hydra's own setting, hydra.launcher), so that each of the
    launcher x profile pairs plans as its profile alone does."""
    from omegaconf import OmegaConf

    from vista_exp.distributed import world_size
    from vista_exp.planning import stage_plan
    from vista_exp.strategies import STRATEGIES

    def job_config(cfg) -> dict:
        return {k: v for k, v in OmegaConf.to_container(cfg, resolve=False).items() if k != "hydra"}

    jobs = {}
    for profile in PROFILES:
        args = [f"trainer={trainer}", f"profile={profile}", "data=libero_spatial"]
        cfg = compose(config_name="run", overrides=args, return_hydra_config=True)  # the caller's search path
        assert cfg.trainer.strategy in STRATEGIES and int(cfg.trainer.num_nodes) == 1
        for key in ("stage0", "stage1", "stage2"):
            plan = stage_plan(cfg, cfg[key])
            assert plan.world == world_size(cfg.trainer) and plan.per_device * plan.accumulation * plan.world == plan.global_batch
        jobs[profile] = job_config(cfg)
    for launcher, profile in zip(LAUNCHERS[1:], PROFILES * 2):  # each launcher once, the profiles taken in turn
        args = [f"trainer={trainer}", f"profile={profile}", "data=libero_spatial", f"hydra/launcher={launcher}"]
        cfg = compose(config_name="run", overrides=args, return_hydra_config=True)
        assert "_target_" in cfg.hydra.launcher, (launcher, OmegaConf.to_yaml(cfg.hydra.launcher))
        assert job_config(cfg) == jobs[profile], (launcher, profile)


def test_the_paper_profile_is_the_appendix_per_suite():
    expected = {
        "libero_spatial": (60000, 20000),
        "libero_object": (60000, 30000),
        "libero_goal": (60000, 20000),
        "libero_10": (80000, 30000),
    }
    for suite, (stage0, stage2) in expected.items():
        cfg = compose_job("profile=paper", f"data={suite}")
        assert (cfg.stage0.max_steps, cfg.stage1.max_steps, cfg.stage2.max_steps) == (stage0, 60000, stage2)
        assert (cfg.data.batch_size, cfg.stage1.batch_size, cfg.stage2.batch_size) == (128, 16, 96)
        assert (cfg.stage0.lr, cfg.stage1.lr, cfg.stage2.lr) == (5e-4, 1e-5, 5e-4)
        assert {cfg[k].schedule for k in ("stage0", "stage1", "stage2")} == {"constant"}
        assert cfg.data.val_fraction == 0 and cfg.data.render_size == 256 and cfg.model.image_size == 224


def test_the_paper_profile_gives_calvin_its_appendix_rows_in_epochs():
    from vista_exp.planning import stage_steps

    cfg = compose_job("profile=paper", "data=calvin_abc")
    assert cfg.stage0.max_steps == 200000 and cfg.data.batch_size == 128
    assert (cfg.stage1.epochs, cfg.stage1.batch_size, cfg.stage2.epochs, cfg.stage2.batch_size) == (5, 48, 12, 96)
    assert cfg.data.render_size == 200 and cfg.tracks.segment_length is None  # whole windows tracked
    # epochs become steps from the store's sample count: 5 passes over 10,000 samples at 48
    assert stage_steps(cfg, cfg.stage1, samples=10_000) == 1042 and stage_steps(cfg, cfg.stage2, samples=10_000) == 1250
    oft = compose_job("profile=paper", "data=calvin_abc", "head=oft")
    assert (oft.stage2.epochs, oft.stage2.batch_size) == (6, 64)
    libero = compose_job("profile=paper", "data=libero_spatial")
    assert libero.stage1.epochs is None and libero.stage2.epochs is None and libero.tracks.segment_length == 32
    with pytest.raises(ValueError, match="epochs"):
        stage_steps(cfg, cfg.stage1)


def test_experiment_values_win_over_the_profile_and_the_command_line_over_both(tmp_path):
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "lr_ablation.yaml").write_text(
        textwrap.dedent("""\
        # @package _global_
        stage1:
          lr: 3e-5
          max_steps: 77
        """)
    )
    search = f"hydra.searchpath=[file://{tmp_path}]"
    cfg = compose_job("profile=paper", "experiment=lr_ablation", search)
    assert (cfg.stage1.lr, cfg.stage1.max_steps, cfg.stage1.batch_size) == (3e-5, 77, 16)  # the rest stays the profile's
    cfg = compose_job("profile=paper", "experiment=lr_ablation", search, "stage1.lr=1e-6")
    assert cfg.stage1.lr == 1e-6


def test_the_artifact_hash_changes_with_the_world_size_and_the_data_not_its_path(store_path, tmp_path):
    import shutil

    from vista_exp.pipeline import record_hash, stage_record

    base = ("profile=smoke", f"data.path={store_path}")
    one = record_hash(stage_record(compose_job(*base), "stage0", None))
    assert record_hash(stage_record(compose_job(*base, "trainer.devices=2"), "stage0", None)) != one
    assert record_hash(stage_record(compose_job(*base, "data.max_per_device_batch=2"), "stage0", None)) != one
    for changed in ("trainer.gradient_clip_val=0.5", "trainer.precision=bf16-mixed", "stage0.lr=0.123", "seed=7"):
        assert record_hash(stage_record(compose_job(*base, changed), "stage0", None)) != one, changed  # each trains other weights
    copy = shutil.copytree(store_path, tmp_path / "elsewhere")
    assert record_hash(stage_record(compose_job("profile=smoke", f"data.path={copy}"), "stage0", None)) == one
    from vista_exp.data.synthetic import write_synthetic_store

    other = write_synthetic_store(tmp_path / "other", n_episodes=6, image_size=32, seed=1)
    assert record_hash(stage_record(compose_job("profile=smoke", f"data.path={other}"), "stage0", None)) != one


# ----- no parameter trains without a gradient


@pytest.mark.parametrize("model,head", [("tiny", "discrete"), ("tiny", "oft"), ("prismatic_tiny", "discrete")])
def test_every_trainable_parameter_gets_a_gradient_in_every_stage(store_path, tmp_path, model, head):
    from vista_exp.train import build_datamodule, build_module, setup_stage

    cfg = compose_job(
        "profile=smoke",
        f"data.path={store_path}",
        f"model={model}",
        f"head={head}",
        "trainer.progress_bar=none",
        f"tracks.path={tmp_path}/tracks",
        "tracks.segment_length=8",
        "tracks.segment_stride=4",
        f"output_dir={tmp_path}",
    )
    from vista_exp.pipeline import ensure_tracks

    ensure_tracks(cfg)
    torch.manual_seed(0)
    vla, dm, module = setup_stage(cfg, cfg.stage0)
    for key in ("stage0", "stage1", "stage2"):
        if key == "stage1" and head != "discrete":
            continue
        if key != "stage0":  # what setup_stage does with a parent policy, on the model in memory
            vla.new_adapter(cfg[key].lora)
            vla.train()
            dm, module = build_datamodule(cfg, cfg[key], vla, dm.store), build_module(cfg[key], vla)
        data, stage = dm, module
        data.setup()
        stage.zero_grad(set_to_none=True)
        batch = next(iter(data.train_dataloader()))
        stage.training_step(batch, 0).backward()
        missing = [n for n, p in stage.named_parameters() if p.requires_grad and p.grad is None]
        assert not missing, f"{key}: {len(missing)} trainable tensors without a gradient, e.g. {missing[:3]}"


# ----- the shared-filesystem lock

LOCK_HOLDER = textwrap.dedent("""\
    import sys, time
    from vista_exp.locks import shared_lock
    with shared_lock(sys.argv[1], 60, "the test artifact"):
        print("held", flush=True)
        time.sleep(float(sys.argv[2]))
    """)


def test_a_killed_holders_lock_is_taken_over_and_a_waiter_names_the_holder(tmp_path):
    from vista_exp.locks import shared_lock

    lock = tmp_path / "store" / ".artifact.lock"
    holder = subprocess.Popen([sys.executable, "-c", LOCK_HOLDER, str(lock), "2"], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    waiter = subprocess.run([sys.executable, "-c", LOCK_HOLDER, str(lock), "0"], capture_output=True, text=True, timeout=60)
    assert waiter.returncode == 0 and f"pid {holder.pid} on" in waiter.stdout  # it waited, said for whom, then got it
    holder.wait(timeout=30)
    killed = subprocess.Popen([sys.executable, "-c", LOCK_HOLDER, str(lock), "600"], stdout=subprocess.PIPE, text=True)
    assert killed.stdout.readline().strip() == "held"
    os.kill(killed.pid, signal.SIGKILL)
    killed.wait()
    start = time.monotonic()
    with shared_lock(lock, 30, "the test artifact"):
        assert time.monotonic() - start < 10  # the dead holder's claim is taken over, not waited out
    assert not (lock.parent / (lock.name + ".owner.json")).exists()


def smoke_options(store, artifacts) -> list[str]:
    """vista-run's smoke pipeline on `store` into `artifacts`, with no evaluation, VC or progress bar."""
    return [
        "profile=smoke",
        f"data.path={store}",
        "logger=csv",
        "trainer.progress_bar=none",
        "vc.enabled=false",
        "pipeline.evaluate=false",
        f"pipeline.artifacts={artifacts}",
    ]


def smoke_run(store, artifacts, out, *args, env=None):
    cmd = [str(BIN / "vista-run"), *smoke_options(store, artifacts), f"hydra.run.dir={out}", *args]
    return clis.popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


@pytest.mark.slow
def test_two_jobs_needing_one_artifact_train_it_once(store_path, tmp_path):
    from vista_exp.pipeline import trained_counts

    artifacts = tmp_path / "artifacts"
    jobs = [smoke_run(store_path, artifacts, tmp_path / f"job{i}", "pipeline.stages=[stage0]") for i in range(2)]
    outs = [clis.communicate(job, 600) for job in jobs]
    assert all(job.returncode == 0 for job in jobs), [o[1][-2000:] for o in outs]
    assert trained_counts(artifacts) == {"stage0": 1}
    said = "".join(o[0] for o in outs)
    assert said.count("stage0 (sft): trained") == 1 and said.count("stage0 (sft): reused") == 1
    folder = next(artifacts.glob("stage0-*"))
    assert (folder / "COMPLETE").stat().st_mode & 0o777 == 0o666 & ~current_umask()
    # the weights too: safetensors itself creates its files 0600, unreadable by the store's other users
    assert (folder / "policy" / "model.safetensors").stat().st_mode & 0o777 == 0o666 & ~current_umask()
    assert folder.stat().st_mode & 0o777 == 0o777 & ~current_umask()


def current_umask() -> int:
    from vista_exp.fileio import current_umask

    return current_umask()


# ----- DDP on the CPU through vista-run


@pytest.mark.slow
def test_a_two_process_ddp_pipeline_writes_once_and_matches_one_process(store_path, tmp_path):
    """2 processes (gloo) through vista-run at the global batch of 4: Stage 0 and Stage 1 train once, rank 0
    alone writes, and Stage 0's weights equal a one-process run's at the same global batch. A SIGTERM that
    reaches rank 1 alone, mid-Stage-0, stops both ranks after the same step with one checkpoint (it had
    deadlocked in Lightning's SIGTERM handler), and the re-run ends with the uninterrupted weights."""
    from vista_exp.pipeline import trained_counts

    stages = [
        "pipeline.stages=[stage0,stage1]",
        "data.batch_size=4",
        f"tracks.path={tmp_path}/tracks",
        "tracks.segment_length=8",
        "tracks.segment_stride=4",
    ]
    ddp_args = (*stages, "trainer.devices=2", "trainer.strategy=ddp")
    ddp = smoke_run(store_path, tmp_path / "ddp", tmp_path / "job_ddp", *ddp_args)
    out, err = clis.communicate(ddp, 900)
    assert ddp.returncode == 0, clis.stderr_report(err)
    preempt = {**os.environ, "VISTA_KILL_AT": "sft@3", "VISTA_KILL_SIGNAL": "TERM", "VISTA_KILL_RANK": "1"}
    stopped = smoke_run(store_path, tmp_path / "stopped", tmp_path / "job_stopped", *ddp_args, env=preempt)
    _, err_stopped = clis.communicate(stopped, 300)  # a deadlock ends here as a timeout
    assert stopped.returncode == 143, clis.stderr_report(err_stopped)
    assert err_stopped.count("sft: stopped by SIGTERM at step 3; checkpoint") == 2, clis.stderr_report(err_stopped)  # both ranks
    [staging] = (tmp_path / "stopped").glob(".stage0-*.staging")
    assert torch.load(staging / "checkpoints" / "last.ckpt", weights_only=True)["global_step"] == 3
    resumed = smoke_run(store_path, tmp_path / "stopped", tmp_path / "job_stopped", *ddp_args)
    out_resumed, err_resumed = clis.communicate(resumed, 900)
    assert resumed.returncode == 0 and "resumed at step 3" in out_resumed, clis.stderr_report(err_resumed)
    assert not (tmp_path / "job_stopped" / ".ranks").exists()
    for name in ("stage0", "stage1"):
        a, b = (load_file(str(next((tmp_path / d).glob(f"{name}-*")) / "policy" / "model.safetensors")) for d in ("ddp", "stopped"))
        assert all(torch.equal(a[k], b[k]) for k in a), name
    # Stage 0 alone: its artifact is the same whether or not later stages follow, and only its weights are compared
    one = smoke_run(store_path, tmp_path / "one", tmp_path / "job_one", *stages, "pipeline.stages=[stage0]")
    out1, err1 = clis.communicate(one, 900)
    assert one.returncode == 0, err1[-3000:]
    assert trained_counts(tmp_path / "ddp") == {"stage0": 1, "stage1": 1}
    assert out.count("stage0 (sft): trained") == 1  # printed by rank 0 only
    assert not (tmp_path / "job_ddp" / ".ranks").exists() and (tmp_path / "job_ddp" / "pipeline.json").exists()
    ddp_folder, one_folder = (next((tmp_path / d).glob("stage0-*")) for d in ("ddp", "one"))
    assert ddp_folder.name != one_folder.name  # the world size is part of the hash
    record = json.loads((ddp_folder / "record.json").read_text())
    assert record["record"]["batch"] == {"global_batch": 4, "world": 2, "per_device": 2, "accumulation": 1}
    a, b = (load_file(str(f / "policy" / "model.safetensors")) for f in (ddp_folder, one_folder))
    assert set(a) == set(b)
    worst = max((a[k] - b[k]).abs().max().item() for k in a)
    assert worst < 1e-4, worst
    # a later stage names its parent relatively: the whole store still loads after a move
    from vista_exp.models.policy import load_policy

    moved = tmp_path / "moved" / "store"
    moved.parent.mkdir()
    (tmp_path / "ddp").rename(moved)
    assert load_policy(next(moved.glob("stage1-*")) / "policy").head.name == "discrete"
    ddp_folder = moved / ddp_folder.name
    seconds = {
        name: json.loads((f / "train_summary.json").read_text())["train_seconds"] for name, f in (("ddp", ddp_folder), ("one", one_folder))
    }
    print(f"Stage 0, 6 steps at global batch 4: 2 processes {seconds['ddp']:.2f} s, 1 process {seconds['one']:.2f} s")


# ----- FSDP on the CPU through vista-train


def fsdp_train(store, out, *extra, env=None):
    """vista-train's Stage 0 of prismatic_tiny (OpenVLA's architecture) with an all_linear adapter, 5 steps at
    the global batch of 4: frozen base weights beside trainable adapter matrices in every unit."""
    cmd = [
        str(BIN / "vista-train"),
        "profile=smoke",
        f"data.path={store}",
        "logger=csv",
        "trainer.progress_bar=none",
        "vc.enabled=false",
        "model=prismatic_tiny",
        "model/lora=all_linear",
        "trainer.max_steps=5",
        "trainer.val_check_interval=5",
        "data.batch_size=4",
        f"hydra.run.dir={out}",
        *extra,
    ]
    return clis.run(cmd, capture_output=True, text=True, timeout=600, env=env)


@pytest.mark.slow
def test_fsdp_on_two_cpu_processes_matches_one_process_and_resumes(store_path, tmp_path):
    """trainer=fsdp on 2 gloo processes: torch's fully_shard over the project's units. After 5 steps the
    gathered policy equals one process's to 1e-5 and loads; a SIGTERM that reaches rank 1 alone mid-run stops
    both ranks with one checkpoint of the trained tensors only, and the re-run ends on the uninterrupted weights."""
    from vista_exp.models.policy import load_policy

    fsdp = ("trainer=fsdp", "trainer.accelerator=cpu", "trainer.precision=32-true", "trainer.devices=2")
    sharded = fsdp_train(store_path, tmp_path / "fsdp", *fsdp)
    assert sharded.returncode == 0, clis.stderr_report(sharded.stderr)
    one = fsdp_train(store_path, tmp_path / "one")
    assert one.returncode == 0, one.stderr[-3000:]
    a, b = (load_file(str(tmp_path / d / "policy" / "model.safetensors")) for d in ("fsdp", "one"))
    assert set(a) == set(b) and all("lora_" in k for k in a)  # the adapter, gathered whole
    worst = max((a[k] - b[k]).abs().max().item() for k in a)
    assert worst < 1e-5, worst
    policy = load_policy(tmp_path / "fsdp" / "policy")
    image = torch.zeros(32, 32, 3, dtype=torch.uint8).numpy()
    assert policy.act([image], ["pick up the bowl"]).shape == (1, policy.horizon, policy.action_dim)

    preempt = {**os.environ, "VISTA_KILL_AT": "sft@3", "VISTA_KILL_SIGNAL": "TERM", "VISTA_KILL_RANK": "1", "WANDB_MODE": "offline"}
    stopped = fsdp_train(store_path, tmp_path / "stopped", *fsdp, env=preempt)
    assert stopped.returncode == 143, clis.stderr_report(stopped.stderr)
    assert stopped.stderr.count("sft: stopped by SIGTERM at step 3; checkpoint") == 2, clis.stderr_report(stopped.stderr)  # both ranks
    checkpoint = torch.load(tmp_path / "stopped" / "checkpoints" / "last.ckpt", weights_only=True)
    assert checkpoint["global_step"] == 3 and set(checkpoint["state_dict"]) == {f"vla.{k}" for k in a}
    resumed = fsdp_train(store_path, tmp_path / "stopped", *fsdp)
    assert resumed.returncode == 0 and "resumed at step 3" in resumed.stdout + resumed.stderr, clis.stderr_report(resumed.stderr)
    c = load_file(str(tmp_path / "stopped" / "policy" / "model.safetensors"))
    assert all(torch.equal(a[k], c[k]) for k in a)


def test_a_multirun_with_ddp_is_refused_before_any_work(store_path, tmp_path):
    proc = clis.run(
        [
            str(BIN / "vista-run"),
            "-m",
            "profile=smoke",
            f"data.path={store_path}",
            "trainer.devices=2",
            "trainer.strategy=ddp",
            f"hydra.sweep.dir={tmp_path}/sweep",
            f"pipeline.artifacts={tmp_path}/a",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "ddp_spawn" in proc.stderr and "relaunch the sweep" in proc.stderr
    assert not (tmp_path / "a").exists()


@pytest.mark.slow
def test_ddp_spawn_runs_a_multirun_and_brings_the_trained_weights_back(store_path, tmp_path):
    """In a multirun, ddp_spawn's workers live inside trainer.fit: the sweep is not relaunched, and the weights
    rank 0 trained come back to the job's process, which saves them."""
    common = [
        "profile=smoke",
        f"data.path={store_path}",
        "logger=csv",
        "trainer.progress_bar=none",
        "vc.enabled=false",
        "pipeline.evaluate=false",
        "pipeline.stages=[stage0]",
        "data.batch_size=4",
    ]
    spawn = clis.run(
        [
            str(BIN / "vista-run"),
            "-m",
            *common,
            "trainer.devices=2",
            "trainer.strategy=ddp_spawn",
            f"pipeline.artifacts={tmp_path}/spawn",
            f"hydra.sweep.dir={tmp_path}/sweep",
            "seed=0",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert spawn.returncode == 0, clis.stderr_report(spawn.stderr)
    one = clis.run(
        [str(BIN / "vista-run"), *common, f"pipeline.artifacts={tmp_path}/one", f"hydra.run.dir={tmp_path}/job"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert one.returncode == 0, one.stderr[-3000:]
    a, b = (load_file(str(next((tmp_path / d).glob("stage0-*")) / "policy" / "model.safetensors")) for d in ("spawn", "one"))
    assert max((a[k] - b[k]).abs().max().item() for k in a) < 1e-4
    spawned, alone = (json.loads((next((tmp_path / d).glob("stage0-*")) / "train_summary.json").read_text()) for d in ("spawn", "one"))
    assert spawned["steps"] == alone["steps"] > 0 and spawned["samples_per_second"] > 0  # the spawned rank 0's steps
    assert not list((tmp_path / "spawn").rglob(".progress.json"))


def test_ranks_follow_rank_zeros_decisions_and_stop_when_it_fails(tmp_path, monkeypatch):
    import threading

    from vista_exp.distributed import RankChannel
    from vista_exp.errors import VistaError

    monkeypatch.setenv("VISTA_RUN_ID", "test")
    other = RankChannel(tmp_path, 1, 2, timeout=30)  # started before rank 0, as SLURM may start it
    zero = RankChannel(tmp_path, 0, 2, timeout=30)
    threading.Timer(0.5, zero.decide, ("stage0", {"action": "reuse"})).start()
    assert other.decision("stage0") == {"action": "reuse"}
    threading.Timer(0.5, zero.abort, ("stage1 diverged",)).start()
    start = time.monotonic()
    with pytest.raises(VistaError, match="rank 0 stopped: stage1 diverged"):
        other.decision("stage1")
    assert time.monotonic() - start < 5
    zero.folder.joinpath("abort.json").unlink()
    closing = threading.Timer(0.5, zero.close, (False,))  # the folder goes (rank 0's output guard after a failure)
    closing.start()
    with pytest.raises(VistaError, match="removed its decisions"):
        other.decision("stage2")
    closing.join()
    zero = RankChannel(tmp_path, 0, 2, timeout=30)
    other.done()
    zero.close(others_started=True)
    assert not (tmp_path / ".ranks").exists()


@pytest.mark.parametrize("model", ["tiny", "prismatic_tiny"])
def test_gradient_checkpointing_gives_the_same_loss_and_gradients(store_path, tmp_path, model):
    from vista_exp.models.policy import set_gradient_checkpointing
    from vista_exp.train import setup_stage

    cfg = compose_job("profile=smoke", f"data.path={store_path}", f"model={model}", f"output_dir={tmp_path}")
    torch.manual_seed(0)
    vla, dm, module = setup_stage(cfg, cfg.stage0)
    dm.setup()
    batch = next(iter(dm.train_dataloader()))
    grads = []
    for on in (False, True):
        set_gradient_checkpointing(vla, on)
        vla.train()
        vla.zero_grad(set_to_none=True)
        loss = vla.loss(batch)
        loss.backward()
        grads.append((loss.item(), {n: p.grad.clone() for n, p in vla.named_parameters() if p.grad is not None}))
    (l0, g0), (l1, g1) = grads
    assert abs(l0 - l1) < 1e-6 and g0.keys() == g1.keys()
    assert max((g0[k] - g1[k]).abs().max().item() for k in g0) < 1e-5


def test_an_evaluation_only_job_refuses_to_train(store_path, tmp_path):
    proc = clis.run(
        [
            str(BIN / "vista-run"),
            "profile=smoke",
            f"data.path={store_path}",
            "pipeline.stages=[stage0]",
            "pipeline.train=false",
            f"pipeline.artifacts={tmp_path}/a",
            f"hydra.run.dir={tmp_path}/job",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 2 and "pipeline.train=false" in proc.stderr and "pipeline.train=true" in proc.stderr
    assert not list((tmp_path / "a").glob("stage0-*"))


def test_a_slurm_request_no_node_can_hold_is_named_before_submitting(tmp_path):
    """SLURM accepts a job asking more than any node of its partition has, and leaves it pending for ever: the
    slurm_cpu launcher's own defaults (4 CPUs, 16 GB) on a 2-CPU, 15.6 GB node. The sweep stops first."""
    from omegaconf import OmegaConf

    from vista_exp.slurm import request_problem

    launcher = OmegaConf.create({"cpus_per_task": 4, "tasks_per_node": 1, "mem_gb": 16})
    problem = request_problem(launcher, ("debug", [(2, 16000)]))
    assert "at most 2 CPUs and 15.6 GB" in problem.problem and "cpus_per_task=2 hydra.launcher.mem_gb=15" in problem.fix
    assert request_problem(OmegaConf.create({"cpus_per_task": 2, "tasks_per_node": 1, "mem_gb": 15}), ("debug", [(2, 16000)])) is None
    assert request_problem(launcher, ("small", [(2, 16000), (8, 64000)])) is None  # one node that holds it suffices


@pytest.mark.skipif(shutil.which("sinfo") is None, reason="no SLURM on this machine (sinfo)")
def test_a_sweep_on_a_real_slurm_stops_before_submitting_what_no_node_holds(tmp_path):
    from omegaconf import OmegaConf

    from vista_exp.slurm import partition_nodes, request_problem

    launcher = OmegaConf.create({"cpus_per_task": 4, "tasks_per_node": 1, "mem_gb": 16})  # slurm_cpu's defaults
    found = partition_nodes(None)
    if found is None:
        pytest.skip("sinfo is installed but no SLURM controller answers it")
    name, nodes = found
    if request_problem(launcher, (name, nodes)) is None:
        pytest.skip(f"partition {name!r} holds the slurm_cpu defaults")
    sweep = tmp_path / "sweep"
    proc = clis.run(
        ["vista-run", "-m", "hydra/launcher=slurm_cpu", f"hydra.sweep.dir={sweep}", "profile=smoke", "pipeline.train=false", "seed=0,1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "SLURM would leave every job pending" in proc.stderr, proc.stderr[-2000:]
    assert not sweep.exists()
