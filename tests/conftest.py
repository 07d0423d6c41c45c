"""Shared fixtures: a small generated store and a tiny VLA built from the project's own configs."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

# OpenMP threads that finish a parallel region sleep at once instead of spinning (libgomp spins by default):
# a command pinned at 2 threads on one worker's core otherwise keeps both cores busy between its small ops and
# starves the other worker (tests/test_pipeline.py beside tests/test_eval_cli.py: 188-303 s against 107 s on
# 2 cores). The sums' order follows the thread count, not the wait policy, so every recorded digest holds.
# Set before torch loads libgomp, which reads it once; the commands the tests start inherit it.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
# under pytest-xdist each of the -n workers takes one core: torch's threads here and in the commands the tests
# start (the smoke profile reads VISTA_THREADS), so workers do not oversubscribe the machine; the inductor's
# compile workers as well (read when torch._inductor loads): a pool of them, each importing torch, only adds
# work on a worker's one core (test_decoding alone on 2 cores: 140 s with the default pool, 126-130 s without;
# the count decides only whether the kernels compile in a pool, not which kernels)
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("VISTA_THREADS", str(max(1, (os.cpu_count() or 2) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))))
    os.environ.setdefault("TORCHINDUCTOR_COMPILE_THREADS", os.environ["VISTA_THREADS"])

import torch  # noqa: E402
from hydra import compose, initialize_config_dir  # noqa: E402

import vista_exp  # noqa: E402, F401  (importing it registers the config schema that every group file starts from)

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
# every Python process a test starts prints its stacks on SIGABRT: clis.communicate sends it to a command that
# outlives its timeout, so a hang fails its test with where it was stuck
os.environ.setdefault("PYTHONFAULTHANDLER", "1")
torch.set_num_threads(int(os.environ.get("VISTA_THREADS", "2")))

CONF = Path(__file__).resolve().parents[1] / "conf"


def compose_cfg(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


@pytest.fixture(scope="session")
def store_path(tmp_path_factory) -> Path:
    from vista_exp.data.synthetic import write_synthetic_store

    return write_synthetic_store(tmp_path_factory.mktemp("store") / "synthetic", n_episodes=6, image_size=32, seed=0)


@pytest.fixture(scope="session")
def cfg(store_path, tmp_path_factory):
    return compose_cfg("profile=smoke", f"data.path={store_path}", f"output_dir={tmp_path_factory.mktemp('run')}")


@pytest.fixture
def tiny(cfg):
    """(vla, datamodule) for the smoke profile; seeded."""
    from vista_exp.train import setup

    torch.manual_seed(0)
    vla, dm, _ = setup(cfg)
    dm.setup()
    return vla, dm


@pytest.fixture
def batch(tiny):
    from vista_exp.data.samples import collate

    vla, dm = tiny
    return collate([dm.train_set[i] for i in (0, 5, 11, 17)], vla.tokenizer.pad_id)


MW_TASKS = ["reach-v3", "drawer-close-v3"]


def built_once(tmp_path_factory, name: str, build) -> Path:
    """build(folder) into a folder that every pytest-xdist worker of this run shares (the first worker to ask
    builds it under a file lock, the others wait and reuse it), or into this process's own folder without xdist.
    Only for what is the same whoever builds it: seeded, and trained at a pinned thread count."""
    from filelock import FileLock

    if not os.environ.get("PYTEST_XDIST_WORKER"):
        folder = tmp_path_factory.mktemp(name)
        build(folder)
        return folder
    folder = tmp_path_factory.getbasetemp().parent / name  # the run's folder, above each worker's own
    with FileLock(f"{folder}.lock"):
        if not (folder / ".built").exists():
            shutil.rmtree(folder, ignore_errors=True)  # what a worker that failed mid-build left
            folder.mkdir()
            build(folder)
            (folder / ".built").touch()
    return folder


def compose_named(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


@pytest.fixture(scope="session")
def mw_store(tmp_path_factory) -> Path:
    """Meta-World's scripted expert: 2 demonstrations of reach-v3 and drawer-close-v3 at 32 px, one shard each
    (vista-demos' entry point, in this process, with 2 workers). Shared by every test that needs Meta-World demonstrations."""
    from vista_exp.demos import run

    os.environ.setdefault("MUJOCO_GL", "egl")

    def build(folder: Path) -> None:
        run(
            compose_named(
                "demos",
                f"data.path={folder / 'store'}",
                "data.render_size=32",
                "demos.per_task=2",
                "demos.block=1",
                "demos.workers=2",  # in parallel, as users run it
                f"data.tasks=[{','.join(MW_TASKS)}]",
            )
        )

    return built_once(tmp_path_factory, "mw", build) / "store"


# the trained fixtures' episodes are recorded (tests/fixtures/runner_episodes.json): they train at one thread
# count however many pytest-xdist workers run, since the float sums' order follows it
PINNED_THREADS = 2


def train_pinned(cfg):
    """vista-train's entry point in this process at cfg.threads, this process's own thread count restored after."""
    from vista_exp.train import run as train

    threads = torch.get_num_threads()
    try:
        return train(cfg)
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def mw_policies(mw_store, tmp_path_factory) -> dict[str, Path]:
    """head -> a smoke Stage 0 policy folder trained on mw_store (vista-train's entry point, in this process):
    the one trained Meta-World policy per head that evaluation tests share."""
    heads = ("discrete", "oft")

    def build(root: Path) -> None:
        for head in heads:
            train_pinned(
                compose_named(
                    "train",
                    "profile=smoke",
                    f"threads={PINNED_THREADS}",
                    "data=metaworld_mt10",
                    f"data.path={mw_store}",
                    f"data.tasks=[{','.join(MW_TASKS)}]",
                    "data.render_size=32",
                    f"head={head}",
                    "logger=csv",
                    "trainer.progress_bar=none",
                    f"output_dir={root}/{head}",
                )
            )

    root = built_once(tmp_path_factory, "mw_policies", build)
    return {head: root / head / "policy" for head in heads}


# seconds per test file under `make test` (benchmarks/suite_durations.py --file-seconds): pytest-xdist hands
# whole files out in collection order (Makefile: --no-loadscope-reorder), so the longest go first and the two
# workers end together; a file not measured yet goes first, since it may be long
FILE_SECONDS = json.loads((Path(__file__).parent / "file_seconds.json").read_text())


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: -FILE_SECONDS.get(f"tests/{item.path.name}", float("inf")))
