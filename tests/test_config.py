from pathlib import Path

import pytest
from conftest import CONF, compose_cfg, compose_named
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

GROUPS = ["data", "model", "model/lora", "head", "tracker", "tracks", "stage", "trainer", "logger", "profile", "experiment"]


def options():
    for group in GROUPS:
        for f in sorted((CONF / group).glob("*.yaml")):
            yield group, f.stem


@pytest.mark.parametrize("group,option", list(options()))
def test_every_group_option_composes(group, option):
    """Under vista-train (`stage=` is its group) and vista-run (experiments are its runs), each resolved."""
    if group != "experiment" or option == "metaworld_demo":
        cfg = compose_cfg(f"{group}={option}", "output_dir=/tmp/x")
        OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves
        assert cfg.horizon >= 1 and cfg.stage.name and cfg.model.name and cfg.head.name
    if group != "stage" and option != "metaworld_demo":
        cfg = compose_named("run", f"{group}={option}", "output_dir=/tmp/x")
        OmegaConf.to_container(cfg, resolve=True)
        assert all(cfg[k].name for k in cfg.pipeline.stages) and cfg.eval.env


def test_every_group_has_an_option():
    for group in GROUPS:
        assert list((CONF / group).glob("*.yaml")), group


def test_unknown_key_is_refused():
    with pytest.raises(ConfigCompositionException, match="stage.lerning_rate"):
        compose_cfg("stage.lerning_rate=1e-3")


def test_every_config_key_is_commented():
    """Each `key:` line of every YAML file carries a `#` comment (list items excepted)."""
    missing = []
    for f in sorted(Path(CONF).rglob("*.yaml")):
        for n, line in enumerate(f.read_text().splitlines(), 1):
            body = line.split("#", 1)[0].rstrip()
            if body.strip() and ":" in body and not body.strip().startswith("-") and "#" not in line:
                missing.append(f"{f.relative_to(CONF)}:{n}: {line.strip()}")
    assert not missing, "\n".join(missing)
