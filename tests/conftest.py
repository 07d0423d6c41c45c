"""Shared fixtures: a small generated store and a tiny VLA built from the project's own configs."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("WANDB_SILENT", "true")
torch.set_num_threads(2)

CONF = Path(__file__).resolve().parents[1] / "conf"


def compose_cfg(*overrides: str):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides))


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
