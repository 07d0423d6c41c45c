"""Shared fixtures: a small generated store and a tiny VLA built from the project's own configs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

import vista_exp  # noqa: F401  (importing it registers the config schema that every group file starts from)

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
# every Python process a test starts prints its stacks on SIGABRT: clis.communicate sends it to a command that
# outlives its timeout, so a hang fails its test with where it was stuck
os.environ.setdefault("PYTHONFAULTHANDLER", "1")
# under pytest-xdist each of the -n workers takes one core: torch's threads here and in the commands the tests
# start (the smoke profile reads VISTA_THREADS), so workers do not oversubscribe the machine
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ.setdefault("VISTA_THREADS", str(max(1, (os.cpu_count() or 2) // int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")))))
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


def compose_named(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


@pytest.fixture(scope="session")
def mw_store(tmp_path_factory) -> Path:
    """Meta-World's scripted expert: 2 demonstrations of reach-v3 and drawer-close-v3 at 32 px, one shard each
    (vista-demos' entry point, in this process, with 2 workers). Shared by every test that needs Meta-World demonstrations."""
    from vista_exp.demos import run

    os.environ.setdefault("MUJOCO_GL", "egl")
    path = tmp_path_factory.mktemp("mw") / "store"
    run(
        compose_named(
            "demos",
            f"data.path={path}",
            "data.render_size=32",
            "demos.per_task=2",
            "demos.block=1",
            "demos.workers=2",  # in parallel, as users run it
            f"data.tasks=[{','.join(MW_TASKS)}]",
        )
    )
    return path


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
    root = tmp_path_factory.mktemp("mw_policies")
    policies = {}
    for head in ("discrete", "oft"):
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
        policies[head] = root / head / "policy"
    return policies
