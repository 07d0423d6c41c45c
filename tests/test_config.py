import re
from pathlib import Path

import pytest
from conftest import CONF, compose_cfg, compose_named
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

GROUPS = [
    "data",
    "model",
    "model/lora",
    "head",
    "tracker",
    "tracks",
    "distill_loss",
    "eval",
    "stage",
    "trainer",
    "logger",
    "profile",
    "experiment",
]
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def options():
    for group in GROUPS:
        for f in sorted((CONF / group).glob("*.yaml")):
            yield group, f.stem


@pytest.mark.parametrize("group,option", list(options()))
def test_every_group_option_composes(group, option):
    """Under vista-train (`stage=` is its group) and vista-run (experiments are its runs), each resolved, every
    key a plain name (a defaults entry whose package swallowed its comment, `x@_here_# ...`, puts its schema
    under a key of that text instead of over the group's values)."""
    if group not in ("experiment", "eval") or option == "metaworld_demo":  # vista-train evaluates nothing
        cfg = compose_cfg(f"{group}={option}", "output_dir=/tmp/x")
        assert not odd_keys(OmegaConf.to_container(cfg, resolve=True))  # every interpolation resolves
        assert cfg.horizon >= 1 and cfg.stage.name and cfg.model.name and cfg.head.name
    if group != "stage" and option != "metaworld_demo":
        cfg = compose_named("run", f"{group}={option}", "output_dir=/tmp/x")
        assert not odd_keys(OmegaConf.to_container(cfg, resolve=True))
        assert all(cfg[k].name for k in cfg.pipeline.stages) and cfg.eval.env


def odd_keys(node, path: str = "") -> list[str]:
    """The dotted paths of every key under node that is not a plain name."""
    if isinstance(node, list):
        return [p for i, item in enumerate(node) for p in odd_keys(item, f"{path}[{i}]")]
    if not isinstance(node, dict):
        return []
    odd = [f"{path}.{k}" for k in node if not NAME.fullmatch(str(k))]
    return odd + [p for k, v in node.items() for p in odd_keys(v, f"{path}.{k}")]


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
