"""Mid-stage resume: a stage killed (SIGKILL) or stopped (SIGTERM) part-way resumes from its last checkpoint
and ends with the weights of an uninterrupted run, bit for bit on the CPU; the sampler and the per-sample
draws that make that possible."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from vista_exp.data.batching import GlobalBatchSampler, SeededSamples
from vista_exp.distributed import BatchPlan

BIN = Path(sys.executable).parent
STEPS = 24
STAGE0_ONLY = "pipeline.stages=[stage0]"  # the SIGTERM and Ctrl-C cases: one stage is enough, and quicker


def test_the_sampler_starts_an_epoch_part_way_and_keys_carry_the_epoch():
    plan = BatchPlan(8, 1, 4, 2)
    sampler = GlobalBatchSampler(50, plan, 0, seed=1)
    sampler.set_epoch(2)
    full = list(sampler)
    assert all(50 * 2 <= k < 50 * 3 for batch in full for k in batch)
    sampler.skip = 5
    assert list(sampler) == full[5:]
    assert list(sampler) == full  # the skip is used once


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


def run(tmp_path, artifacts, *extra):
    return subprocess.Popen(
        [str(BIN / "vista-run"), "profile=smoke", f"pipeline.artifacts={artifacts}", "pipeline.evaluate=false",
         "logger=csv", "vc.enabled=false", *[f"stage{i}.max_steps={STEPS}" for i in range(3)],
         *[f"stage{i}.checkpoint_every=3" for i in range(3)], f"hydra.run.dir={tmp_path / 'job'}",
         f"tracks.path={tmp_path / 'tracks'}", "tracks.segment_length=8", "tracks.segment_stride=4", *extra],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "WANDB_MODE": "offline"},
        # a suite started in the background (`nohup ... &`) ignores SIGINT, and a child would inherit that and
        # never see the Ctrl-C the test sends: the child starts with the default action, as from a terminal
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def weights(artifacts: Path) -> dict[str, bytes]:
    return {p.parent.parent.name.split("-")[0]: p.read_bytes() for p in sorted(artifacts.glob("stage*/policy/model.safetensors"))}


def interrupt_when_checkpointed(proc, artifacts: Path, key: str, sig: int, timeout: float = 240) -> None:
    """Send `sig` once stage `key`'s staging folder holds a checkpoint."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if list(artifacts.glob(f".{key}-*.staging/checkpoints/last.ckpt")):
            proc.send_signal(sig)
            return
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before {key} checkpointed: {proc.stderr.read()[-2000:]}")
        time.sleep(0.01)
    proc.kill()
    raise AssertionError(f"{key} never checkpointed")


def interrupted(tmp_path, artifacts: Path, store_path, key: str, sig: int, *extra: str) -> tuple[int, str]:
    """(exit code, stderr) of a run sent `sig` once stage `key` has checkpointed."""
    proc = run(tmp_path, artifacts, f"data.path={store_path}", "data.augment=true", *extra)
    interrupt_when_checkpointed(proc, artifacts, key, sig)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err


def run_to_the_end(tmp_path, artifacts: Path, store_path, reference: dict[str, bytes], *extra: str) -> None:
    """Re-run the interrupted command: it resumes, finishes, and its weights equal the uninterrupted run's
    (for the stages it trains: a Stage 0 artifact is the same whether or not later stages follow)."""
    proc = run(tmp_path, artifacts, f"data.path={store_path}", "data.augment=true", *extra)
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0 and "resumed at step" in out + err, err[-3000:]
    mine = weights(artifacts)
    assert mine and mine == {k: reference[k] for k in mine}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory, store_path):
    tmp = tmp_path_factory.mktemp("whole")
    proc = run(tmp, tmp / "artifacts", f"data.path={store_path}", "data.augment=true")
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    return weights(tmp / "artifacts")


@pytest.mark.slow
def test_a_sigkill_in_each_stage_resumes_to_the_uninterrupted_weights(tmp_path, store_path, uninterrupted):
    artifacts = tmp_path / "artifacts"
    for key in ("stage0", "stage1", "stage2"):
        assert interrupted(tmp_path, artifacts, store_path, key, signal.SIGKILL)[0] == -signal.SIGKILL
    run_to_the_end(tmp_path, artifacts, store_path, uninterrupted)  # bit for bit, all three stages
    assert not list(artifacts.glob(".*staging"))  # nothing left behind once complete


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_exits_143_and_resumes(tmp_path, store_path, uninterrupted):
    import json

    artifacts = tmp_path / "artifacts"
    code, err = interrupted(tmp_path, artifacts, store_path, "stage0", signal.SIGTERM, STAGE0_ONLY)
    assert code == 143, err[-3000:]
    assert "stopped by SIGTERM at step" in err and "Run the same command again to resume" in err
    stopped = int(err.split("stopped by SIGTERM at step ")[1].split(";")[0])
    run_to_the_end(tmp_path, artifacts, store_path, uninterrupted, STAGE0_ONLY)
    summary = json.loads(next(artifacts.glob("stage0-*/train_summary.json")).read_text())
    assert summary["resumed_from_step"] == stopped  # SIGTERM checkpoints where it stops: no step is lost
    # the stage's time counts the run before the stop too, not only the resumed run's
    assert summary["train_seconds"] > summary["train_seconds_this_run"] > 0


@pytest.mark.slow
def test_ctrl_c_stops_without_a_traceback_and_keeps_the_checkpoint(tmp_path, store_path, uninterrupted):
    artifacts = tmp_path / "artifacts"
    code, err = interrupted(tmp_path, artifacts, store_path, "stage0", signal.SIGINT, STAGE0_ONLY)
    assert code != 0 and "Traceback" not in err, err[-3000:]
    assert list(artifacts.glob(".stage0-*.staging/checkpoints/last.ckpt"))
    run_to_the_end(tmp_path, artifacts, store_path, uninterrupted, STAGE0_ONLY)


@pytest.mark.slow
def test_a_stopped_co_sft_resumes_to_the_uninterrupted_weights(tmp_path, store_path):
    """Co-SFT draws plain and track frames from one mixed dataset: its resume is exact as well."""
    co_sft = "experiment=co_sft"
    whole = tmp_path / "whole"
    whole.mkdir()
    proc = run(whole, whole / "artifacts", f"data.path={store_path}", "data.augment=true", co_sft)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    reference = weights(whole / "artifacts")
    artifacts = tmp_path / "artifacts"
    code, err = interrupted(tmp_path, artifacts, store_path, "stage0", signal.SIGTERM, co_sft)
    assert code == 143 and "co_sft: stopped by SIGTERM at step" in err, err[-3000:]
    run_to_the_end(tmp_path, artifacts, store_path, reference, co_sft)
