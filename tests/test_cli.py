"""`vista-train` end to end through its console script, and its answers to bad input."""

import json
import os
import subprocess
import sys
from pathlib import Path

import clis
import h5py
import numpy as np
import pytest

from vista_exp.data.synthetic import write_synthetic_store
from vista_exp.models import load_policy

BIN = Path(sys.executable).parent


def vista_train(tmp_path, *overrides, env=None, runner=clis.run):
    """runner: clis.run (a preloaded process) or subprocess.run (the installed console script itself)."""
    run_dir = tmp_path / "run"
    cmd = [str(BIN / "vista-train"), "profile=smoke", f"hydra.run.dir={run_dir}", *overrides]
    proc = runner(
        cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300, env={**os.environ, "WANDB_MODE": "offline", **(env or {})}
    )
    return proc, run_dir


@pytest.mark.slow
def test_smoke_profile_trains_end_to_end(tmp_path, store_path):
    proc, run = vista_train(tmp_path, f"data.path={store_path}", runner=subprocess.run)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run / "train_summary.json").read_text())
    assert summary["steps"] == 6 and np.isfinite(summary["metrics"]["val/loss"])
    assert (run / "csv" / "metrics.csv").exists()
    assert list((run / "wandb").glob("offline-run-*")), "wandb offline run missing"
    policy = load_policy(run / "policy")
    a = policy.act([np.zeros((32, 32, 3), np.uint8)], ["move the dot to the blue square"])
    assert a.shape == (1, 8, 7) and np.isfinite(a).all()


@pytest.mark.slow
def test_profiler_report_splits_the_stage_time(tmp_path, store_path, monkeypatch):
    """trainer.profiler=simple: Lightning's report of the fit, beside the stage's summary, timing the hooks that
    benchmarks/train_time_split.py splits the training time into."""
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from train_time_split import profiler_rows, split

    proc, run = vista_train(tmp_path, f"data.path={store_path}", "logger=csv", "trainer.profiler=simple")
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = profiler_rows(run / "fit-profile.txt")
    parts = dict((name, seconds) for name, seconds, _ in split(rows))
    assert parts["forward"] > 0 and parts["backward"] > 0 and parts["validation passes"] > 0
    assert parts["VC measurement at each validation"] > 0  # the smoke profile measures VC at each validation
    assert sum(parts.values()) == pytest.approx(rows["Total"])


@pytest.mark.slow
def test_module_entry_point_and_multirun(tmp_path, store_path):
    cmd = [
        sys.executable,
        "-m",
        "vista_exp.train",
        "-m",
        "profile=smoke",
        "logger=csv",
        f"data.path={store_path}",
        "stage.lr=1e-3,3e-4",
        f"hydra.sweep.dir={tmp_path / 'sweep'}",
        "trainer.max_steps=2",
    ]
    proc = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for job in ("0", "1"):
        assert (tmp_path / "sweep" / job / "policy" / "model.safetensors").exists()


def nan_store(tmp_path):
    root = write_synthetic_store(tmp_path / "nan", n_episodes=3, image_size=32)
    with h5py.File(root / "synthetic.hdf5", "r+") as f:  # corrupt it behind the writer's back
        f["data/demo_1/actions"][2, 0] = np.nan
    return root


BAD = {
    "missing dataset": (lambda tmp, store: [f"data.path={tmp / 'absent'}"], "does not exist"),
    "action dimension": (lambda tmp, store: [f"data.path={store}", "data.action_dim=4"], "data.action_dim=4"),
    "nan actions": (lambda tmp, store: [f"data.path={nan_store(tmp)}"], "NaN or inf"),
    "unknown key": (lambda tmp, store: [f"data.path={store}", "stage.lerning_rate=1"], "lerning_rate"),
    "template without task": (lambda tmp, store: [f"data.path={store}", "prompt.instruction='What now?'"], "{task}"),
    "image size": (lambda tmp, store: [f"data.path={store}", "model.image_size=30"], "patch size"),
    "two modes": (lambda tmp, store: [f"data.path={store}", "-m", "--cfg", "job"], "Only one of --run, --multirun"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_one_message_nonzero_exit_nothing_written(tmp_path, store_path, case):
    make, needle = BAD[case]
    before = sorted(p.name for p in Path(store_path).iterdir())
    proc, run = vista_train(tmp_path, *make(tmp_path, store_path))
    assert proc.returncode != 0
    assert needle in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert not run.exists(), f"left {list(run.rglob('*'))}"
    assert sorted(p.name for p in Path(store_path).iterdir()) == before


def test_a_command_stuck_past_its_timeout_fails_with_the_stacks_it_was_stuck_in():
    """What a hang in any test that runs a command ends in: a failure within the command's timeout that shows
    the command's own Python stack (faulthandler on SIGABRT), not a suite held until the test's timeout."""
    stuck = "import time\n\ndef wait_for_nothing():\n    time.sleep(600)\n\nwait_for_nothing()\n"
    with pytest.raises(clis.Hung) as hung:
        clis.run([sys.executable, "-c", stuck], capture_output=True, text=True, timeout=3)
    assert "in wait_for_nothing" in str(hung.value) and "timed out after 3 seconds" in str(hung.value)
