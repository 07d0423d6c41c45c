"""A mid-stage checkpoint is loaded without running pickled code: a `last.ckpt` planted in a shared artifact
folder is refused with one message, and nothing in it runs (checkpointing.load_checkpoint)."""

import os
import signal
import subprocess
import sys
from pathlib import Path

import clis
import pytest
import torch
from test_resume import kill_env
from torch import nn

from vista_exp.checkpointing import load_checkpoint
from vista_exp.errors import VistaError

BIN = Path(sys.executable).parent


class CreatesAFile:
    """Unpickled, it calls os.system: what a planted checkpoint would do to the next user's resume."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def plant(path: Path, marker: Path) -> None:
    """A torch.save file with the keys a real checkpoint has and a payload among them."""
    torch.save({"global_step": 3, "state_dict": {}, "loops": {}, "rng_states": {}, "callbacks": CreatesAFile(marker)}, path)


def vista_run(tmp_path: Path, store_path: Path, kill_at: str | None = None) -> subprocess.Popen:
    return clis.popen(
        [
            str(BIN / "vista-run"),
            "profile=smoke",
            f"data.path={store_path}",
            f"pipeline.artifacts={tmp_path / 'artifacts'}",
            "pipeline.evaluate=false",
            "pipeline.stages=[stage0]",
            "logger=csv",
            "vc.enabled=false",
            "stage0.checkpoint_every=1",
            f"hydra.run.dir={tmp_path / 'job'}",
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=kill_env(kill_at),
    )


@pytest.mark.slow
def test_a_planted_checkpoint_is_refused_and_never_runs(tmp_path, store_path):
    proc = vista_run(tmp_path, store_path, kill_at="sft@1")  # killed by itself right after its first checkpoint
    _, err = clis.communicate(proc, 600)
    assert proc.returncode == -signal.SIGKILL, err[-3000:]
    found = list((tmp_path / "artifacts").glob(".stage0-*.staging/checkpoints/last.ckpt"))
    ckpt, marker = found[0], tmp_path / "pwned"
    plant(ckpt, marker)
    proc = vista_run(tmp_path, store_path)
    out, err = clis.communicate(proc, 300)
    assert proc.returncode == 2, err[-3000:]
    assert not marker.exists()  # nothing in the file ran
    assert "Traceback" not in err and err.count("error:") == 1, err
    assert f"'{ckpt}' is not a checkpoint this project wrote" in err and "posix.system" in err and "fix: delete" in err
    assert ckpt.exists()  # left for its owner to inspect


def test_vista_train_refuses_a_planted_checkpoint_in_its_output_folder(tmp_path, store_path):
    ckpt, marker = tmp_path / "job" / "checkpoints" / "last.ckpt", tmp_path / "pwned"
    ckpt.parent.mkdir(parents=True)
    plant(ckpt, marker)
    done = clis.run(
        [
            str(BIN / "vista-train"),
            "profile=smoke",
            f"data.path={store_path}",
            "logger=csv",
            "vc.enabled=false",
            f"hydra.run.dir={tmp_path / 'job'}",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=kill_env(),
        timeout=300,
    )
    assert done.returncode == 2 and not marker.exists(), done.stderr[-3000:]
    assert "is not a checkpoint this project wrote" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("content", ["payload", "bare pickle", "foreign dict", "truncated", "folder"])
def test_load_checkpoint_names_every_file_it_refuses(tmp_path, content):
    import pickle

    path, marker = tmp_path / "last.ckpt", tmp_path / "pwned"
    if content == "payload":
        plant(path, marker)
    elif content == "bare pickle":
        path.write_bytes(pickle.dumps({"x": CreatesAFile(marker)}))
    elif content == "foreign dict":
        torch.save({"model": torch.zeros(2)}, path)
    elif content == "truncated":
        torch.save({"global_step": 1, "state_dict": {"w": torch.zeros(1000)}, "loops": {}, "rng_states": {}}, path)
        path.write_bytes(path.read_bytes()[:500])
    else:
        (path / ".metadata").mkdir(parents=True)  # the layout of a sharded (torch.distributed.checkpoint) folder
    with pytest.raises(VistaError) as err:
        load_checkpoint(path)
    assert str(path) in err.value.problem and f"delete '{path}'" in err.value.fix
    assert not marker.exists()


def test_fsdp_reads_a_full_state_checkpoint_weights_only(tmp_path):
    """trainer.strategy=fsdp's loader (Lightning's ModelParallelStrategy, the full-state branch) is told
    weights_only and passes it to torch.load: the planted payload is refused and never runs."""
    import pickle
    from types import SimpleNamespace

    import torch.distributed as dist
    from torch.distributed.device_mesh import init_device_mesh
    from torch.distributed.fsdp import fully_shard

    from vista_exp.strategies import ShardedStrategy

    path, marker = tmp_path / "last.ckpt", tmp_path / "pwned"
    plant(path, marker)
    dist.init_process_group("gloo", init_method=f"file://{tmp_path / 'store'}", rank=0, world_size=1)
    try:
        model = fully_shard(nn.Linear(2, 2), mesh=init_device_mesh("cpu", (1,)))  # a sharded model, as in training
        strategy = ShardedStrategy()
        strategy.model, strategy._lightning_module = model, SimpleNamespace(strict_loading=False)
        with pytest.raises(pickle.UnpicklingError, match="posix.system"):
            strategy.load_checkpoint(path, weights_only=True)
    finally:
        dist.destroy_process_group()
    assert not marker.exists()
