"""Mid-stage resume: a stage killed (SIGKILL) or stopped (SIGTERM) part-way resumes from its last checkpoint
and ends with the weights of an uninterrupted run, bit for bit on the CPU; the sampler and the per-sample
draws that make that possible."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import clis
import pytest
import torch

from vista_exp.data.batching import GlobalBatchSampler, SeededSamples
from vista_exp.distributed import BatchPlan

BIN = Path(sys.executable).parent
STEPS = 12  # per stage, a checkpoint every 3: room for each stage's kill point (sft@5, track_dpo@6:saving, distill@9)
STAGE0_ONLY = "pipeline.stages=[stage0]"  # the SIGTERM and Ctrl-C cases: one stage is enough, and quicker


def test_the_sampler_starts_where_training_is_and_keys_carry_the_epoch():
    plan = BatchPlan(8, 1, 4, 2)
    done = [0]
    sampler = GlobalBatchSampler(50, plan, 0, seed=1, passes_done=lambda: done[0])
    first = list(sampler)
    assert len(first) == len(sampler) == 12
    done[0] = 2 * 12  # two epochs done: the third starts
    full = list(sampler)
    assert all(50 * 2 <= k < 50 * 3 for batch in full for k in batch) and full != first
    done[0] = 2 * 12 + 5  # resumed five passes into it
    assert list(sampler) == full[5:]


@pytest.mark.parametrize("workers", [0, 2])
def test_lightning_runs_each_epoch_in_its_own_order_with_or_without_workers(cfg, tmp_path, workers):
    """What the loader really yields under a Trainer: a new order every epoch (Lightning never calls set_epoch
    on a batch sampler), from the first batch on (its first iterator starts before on_train_start)."""
    import lightning as L
    from omegaconf import OmegaConf

    from vista_exp.train import setup_stage

    c = OmegaConf.merge(cfg, {"data": {"num_workers": workers, "batch_size": 8}, "vc": {"enabled": False}})
    vla, dm, module = setup_stage(c, c.stage, None)
    seen = []

    class Record(L.Callback):
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            seen.append(batch["pixel_values"].clone())

    dm.setup()
    per_epoch = len(dm.train_set) // 8
    trainer = L.Trainer(
        accelerator="cpu",
        max_steps=per_epoch + 2,
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        use_distributed_sampler=False,
        limit_val_batches=0,
        callbacks=[Record()],
        default_root_dir=str(tmp_path),
    )
    trainer.fit(module, dm)
    assert not torch.equal(seen[0], seen[per_epoch]) and not torch.equal(seen[1], seen[per_epoch + 1])


class Draws(torch.utils.data.Dataset):
    def __len__(self):
        return 10

    def __getitem__(self, i):
        return i, torch.randint(0, 2**30, ()).item()


def test_each_sample_draws_from_its_own_seed_and_leaves_the_callers_stream():
    data = SeededSamples(Draws(), seed=3)
    torch.manual_seed(0)
    before = torch.get_rng_state()
    first = [data[k] for k in (0, 13, 7)]
    assert torch.equal(torch.get_rng_state(), before)
    torch.manual_seed(123)
    assert [data[k] for k in (7, 0, 13)] == [first[2], first[0], first[1]]  # any order, any state: the same draws
    assert data[3] != data[13]  # same index, another epoch: another draw


def kill_env(kill_at: str | None = None, signal_name: str = "KILL") -> dict[str, str]:
    """A command's environment: offline W&B, and VISTA_KILL_AT=kill_at with VISTA_KILL_SIGNAL=signal_name
    (where and how it signals itself, checkpointing.kill_point) or neither inherited."""
    env = {k: v for k, v in os.environ.items() if k not in ("VISTA_KILL_AT", "VISTA_KILL_SIGNAL")}
    wanted = {"VISTA_KILL_AT": kill_at, "VISTA_KILL_SIGNAL": signal_name} if kill_at else {}
    return {**env, "WANDB_MODE": "offline", **wanted}


def run(tmp_path, artifacts, *extra, kill_at: str | None = None, signal_name: str = "KILL"):
    """vista-run of Stages 0-2 (STEPS steps each, a checkpoint every 3); kill_at: VISTA_KILL_AT, with
    VISTA_KILL_SIGNAL=signal_name."""
    return clis.popen(
        [
            "vista-run",
            "profile=smoke",
            f"pipeline.artifacts={artifacts}",
            "pipeline.evaluate=false",
            "logger=csv",
            "vc.enabled=false",
            *[f"stage{i}.max_steps={STEPS}" for i in range(3)],
            *[f"stage{i}.checkpoint_every=3" for i in range(3)],
            f"hydra.run.dir={tmp_path / 'job'}",
            f"tracks.path={tmp_path / 'tracks'}",
            "tracks.segment_length=8",
            "tracks.segment_stride=4",
            *extra,
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=kill_env(kill_at, signal_name),
    )


def weights(artifacts: Path) -> dict[str, bytes]:
    return {p.parent.parent.name.split("-")[0]: p.read_bytes() for p in sorted(artifacts.glob("stage*/policy/model.safetensors"))}


# generous: under a loaded 2-core machine a smoke checkpoint can take tens of seconds to appear
CHECKPOINT_WAIT = 600
# one vista-run of three smoke stages takes about a minute on 2 cores: a run still going after RUN_WAIT is stuck,
# and fails its test with its stacks (clis.communicate) instead of holding the suite until the test's timeout
RUN_WAIT = 900
STAGE0_WAIT = 300  # the same for one 12-step vista-train (about 15 s)


def interrupt_when_checkpointed(proc, artifacts: Path, key: str, sig: int, timeout: float = CHECKPOINT_WAIT) -> None:
    """Send `sig` once stage `key`'s staging folder holds a checkpoint (an event, whatever the machine's speed)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if list(artifacts.glob(f".{key}-*.staging/checkpoints/last.ckpt")):
            proc.send_signal(sig)
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before {key} checkpointed: {proc.stderr.read()[-2000:]}")
        time.sleep(0.01)
    proc.kill()
    raise AssertionError(f"{key} never checkpointed within {timeout} s")


def interrupted(tmp_path, artifacts: Path, store_path, key: str, sig: int, *extra: str) -> tuple[int, str]:
    """(exit code, stderr) of a run sent `sig` once stage `key` has checkpointed."""
    proc = run(tmp_path, artifacts, f"data.path={store_path}", "data.augment=true", *extra)
    interrupt_when_checkpointed(proc, artifacts, key, sig)
    _, err = clis.communicate(proc, CHECKPOINT_WAIT)
    return proc.returncode, err


def stopped_by_sigterm(tmp_path, artifacts: Path, store_path, kill_at: str, *extra: str) -> tuple[int, str]:
    """(exit code, stderr) of a run that sends itself SIGTERM at kill_at (a preemption at a known step)."""
    proc = run(tmp_path, artifacts, f"data.path={store_path}", "data.augment=true", *extra, kill_at=kill_at, signal_name="TERM")
    _, err = clis.communicate(proc, CHECKPOINT_WAIT)
    return proc.returncode, err


def run_to_the_end(tmp_path, artifacts: Path, store_path, reference: dict[str, bytes], *extra: str) -> None:
    """Re-run the interrupted command: it resumes, finishes, and its weights equal the uninterrupted run's
    (for the stages it trains: a Stage 0 artifact is the same whether or not later stages follow)."""
    proc = run(tmp_path, artifacts, f"data.path={store_path}", "data.augment=true", *extra)
    out, err = clis.communicate(proc, RUN_WAIT)
    assert proc.returncode == 0 and "resumed at step" in out + err, err[-3000:]
    mine = weights(artifacts)
    assert mine and mine == {k: reference[k] for k in mine}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, store_path):
    tmp = tmp_path_factory.mktemp("whole")
    proc = run(tmp, tmp / "artifacts", f"data.path={store_path}", "data.augment=true")
    out, err = clis.communicate(proc, RUN_WAIT)
    assert proc.returncode == 0, err[-3000:]
    return weights(tmp / "artifacts")


@pytest.mark.slow
@pytest.mark.timeout(3600)  # four runs of three stages; no assertion depends on how fast they go
def test_a_sigkill_in_each_stage_resumes_to_the_uninterrupted_weights(tmp_path, store_path, uninterrupted):
    """Each stage is killed where it kills itself (VISTA_KILL_AT), not where a watcher's signal happens to land:
    Stage 0 two steps after its step-3 checkpoint, Stage 1 in the middle of writing its step-6 checkpoint (it
    resumes from step 3), Stage 2 right after its step-9 checkpoint."""
    artifacts = tmp_path / "artifacts"
    for kill_at in ("sft@5", "track_dpo@6:saving", "distill@9"):
        proc = run(tmp_path, artifacts, f"data.path={store_path}", "data.augment=true", kill_at=kill_at)
        _, err = clis.communicate(proc, RUN_WAIT)
        assert proc.returncode == -signal.SIGKILL, err[-3000:]
    assert list(artifacts.glob(".stage2-*.staging/checkpoints/.last.ckpt.tmp")) == []  # the distill kill came after its write
    run_to_the_end(tmp_path, artifacts, store_path, uninterrupted)  # bit for bit, all three stages
    assert not list(artifacts.glob(".*staging"))  # nothing left behind once complete


# Stage 0 alone (vista-train), 12 steps of 8 samples over the 82 training frames (10 steps an epoch), a
# checkpoint every 2 steps: the kill positions that matter
KILLS = {
    1: "before the first checkpoint (restarts from step 0)",
    5: "a step after a checkpoint (step 5 redone)",
    "6:saving": "in the middle of a checkpoint write (resumes from step 4)",
    10: "at the checkpoint on an epoch's last step",
    11: "on the next epoch's first step (resumes at the boundary)",
    12: "after the last step, before the policy is written (its checkpoint: nothing is retrained)",
}


def train_stage0(job: Path, store_path, augment: bool, workers: int, kill_at: str | None = None):
    return clis.run(
        [
            str(BIN / "vista-train"),
            "profile=smoke",
            f"data.path={store_path}",
            "logger=csv",
            "vc.enabled=false",
            "trainer.progress_bar=none",
            "trainer.max_steps=12",
            "data.batch_size=8",
            "stage.checkpoint_every=2",
            f"data.augment={str(augment).lower()}",
            f"data.num_workers={workers}",
            f"hydra.run.dir={job}",
        ],
        cwd=job.parent,
        capture_output=True,
        text=True,
        env=kill_env(f"sft@{kill_at}" if kill_at else None),
        timeout=STAGE0_WAIT,
    )


@pytest.fixture(scope="module")
def stage0_reference(tmp_path_factory, store_path):
    """augment -> the uninterrupted Stage 0's weights, trained without loader workers."""
    found = {}
    for augment in (True, False):
        job = tmp_path_factory.mktemp("stage0_whole") / "job"
        done = train_stage0(job, store_path, augment, workers=0)
        assert done.returncode == 0, done.stderr[-3000:]
        found[augment] = (job / "policy" / "model.safetensors").read_bytes()
    return found


@pytest.mark.slow
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("augment,workers", [(True, 2), (False, 0)])
def test_kills_at_every_position_that_matters_resume_to_the_same_weights(tmp_path, store_path, stage0_reference, augment, workers):
    """One stage killed at each position of KILLS in turn, each run resuming the last one's checkpoint, ends
    with the uninterrupted run's bytes; with 2 loader workers as without (the reference has none)."""
    job = tmp_path / "job"
    for position in KILLS:
        killed = train_stage0(job, store_path, augment, workers, kill_at=str(position))
        assert killed.returncode == -signal.SIGKILL, f"{KILLS[position]}: {killed.stderr[-3000:]}"
    done = train_stage0(job, store_path, augment, workers)
    assert done.returncode == 0 and "resumed at step 12" in done.stdout + done.stderr, done.stderr[-3000:]
    assert (job / "policy" / "model.safetensors").read_bytes() == stage0_reference[augment]


@pytest.mark.slow
@pytest.mark.timeout(3600)  # several full runs; nothing asserts on their speed
def test_sigterm_saves_a_checkpoint_exits_143_and_resumes(tmp_path, store_path, uninterrupted):
    import json

    artifacts = tmp_path / "artifacts"
    code, err = stopped_by_sigterm(tmp_path, artifacts, store_path, "sft@5", STAGE0_ONLY)
    assert code == 143, err[-3000:]
    assert "stopped by SIGTERM at step" in err and "Run the same command again to resume" in err
    stopped = int(err.split("stopped by SIGTERM at step ")[1].split(";")[0])
    run_to_the_end(tmp_path, artifacts, store_path, uninterrupted, STAGE0_ONLY)
    summary = json.loads(next(artifacts.glob("stage0-*/train_summary.json")).read_text())
    assert summary["resumed_from_step"] == stopped  # SIGTERM checkpoints where it stops: no step is lost
    # the stage's time counts the run before the stop too, not only the resumed run's
    assert summary["train_seconds"] > summary["train_seconds_this_run"] > 0


@pytest.mark.slow
@pytest.mark.timeout(3600)  # several full runs; nothing asserts on their speed
def test_ctrl_c_stops_without_a_traceback_and_keeps_the_checkpoint(tmp_path, store_path, uninterrupted):
    artifacts = tmp_path / "artifacts"
    code, err = interrupted(tmp_path, artifacts, store_path, "stage0", signal.SIGINT, STAGE0_ONLY)
    assert code != 0 and "Traceback" not in err, err[-3000:]
    assert list(artifacts.glob(".stage0-*.staging/checkpoints/last.ckpt"))
    run_to_the_end(tmp_path, artifacts, store_path, uninterrupted, STAGE0_ONLY)


@pytest.mark.slow
@pytest.mark.timeout(3600)  # several full runs; nothing asserts on their speed
def test_a_stopped_co_sft_resumes_to_the_uninterrupted_weights(tmp_path, store_path):
    """Co-SFT draws plain and track frames from one mixed dataset: its resume is exact as well."""
    co_sft = "experiment=co_sft"
    whole = tmp_path / "whole"
    whole.mkdir()
    proc = run(whole, whole / "artifacts", f"data.path={store_path}", "data.augment=true", co_sft)
    _, err = clis.communicate(proc, RUN_WAIT)
    assert proc.returncode == 0, err[-3000:]
    reference = weights(whole / "artifacts")
    artifacts = tmp_path / "artifacts"
    code, err = stopped_by_sigterm(tmp_path, artifacts, store_path, "co_sft@5", co_sft)
    assert code == 143 and "co_sft: stopped by SIGTERM at step" in err, err[-3000:]
    run_to_the_end(tmp_path, artifacts, store_path, reference, co_sft)
