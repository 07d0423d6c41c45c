"""Plug-ins from configs alone: a stage and a simulator that live in tests/plugins/ (their code on PYTHONPATH,
their YAML on Hydra's search path) run through vista-demos and vista-run, with no file under src/ naming them."""

from __future__ import annotations

import json
import os
from pathlib import Path

import clis
import pytest

ROOT = Path(__file__).resolve().parents[1]
PLUGINS = ROOT / "tests" / "plugins"


def plugin_env() -> dict:
    path = os.pathsep.join(p for p in (str(PLUGINS), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path}


def test_nothing_under_src_names_the_plugins():
    for path in (ROOT / "src").rglob("*"):
        if path.suffix in (".py", ".yaml", ".json"):
            text = path.read_text()
            assert "toy_plugins" not in text and "toy_reach" not in text and "smoothed_sft" not in text, path


def run_with_plugins(command: str, *args: str) -> None:
    """One of the project's commands with tests/plugins/conf on Hydra's search path and the plug-ins importable."""
    proc = clis.run(
        [command, f"hydra.searchpath=[file://{PLUGINS / 'conf'}]", *args], capture_output=True, text=True, env=plugin_env(), timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]


@pytest.mark.slow
def test_a_stage_and_a_simulator_from_outside_src_run_through_vista_demos_and_vista_run(tmp_path):
    store, run = tmp_path / "store", tmp_path / "run"
    run_with_plugins(
        "vista-demos", "data=toy_reach", f"data.path={store}", "demos.per_task=6", "demos.workers=1", f"hydra.run.dir={tmp_path / 'demos'}"
    )
    run_with_plugins(
        "vista-run",
        "profile=smoke",
        "data=toy_reach",
        f"data.path={store}",
        "stage@stage1=smoothed_sft",
        "pipeline.stages=[stage0,stage1]",
        "eval=toy_reach",
        "eval.episodes_per_task=2",
        "eval.num_envs=2",
        "logger=csv",
        "trainer.progress_bar=none",
        f"pipeline.artifacts={tmp_path / 'artifacts'}",
        f"hydra.run.dir={run}",
    )
    pipeline = json.loads((run / "pipeline.json").read_text())
    assert [s["name"] for s in pipeline["stages"]] == ["sft", "smoothed_sft"] and all(s["trained"] for s in pipeline["stages"])
    summary = json.loads((Path(pipeline["stages"][1]["artifact"]) / "train_summary.json").read_text())
    assert summary["stage"] == "smoothed_sft"
    results = json.loads((run / "results.json").read_text())
    episodes = results["episodes"]
    assert sorted((e["task"], e["seed"]) for e in episodes) == [(t, 10**9 + i) for t in ("reach-left", "reach-right") for i in range(2)]
    assert results["suite"] == "toy_reach" and all(e["steps"] <= 16 for e in episodes)


@pytest.mark.parametrize(
    "override, message",
    [
        ("stage1.module._target_=no.such.Module", "module._target_=no.such.Module cannot be imported"),
        ("stage1.module._target_=os.path.join", "module._target_=os.path.join is not a StageModule subclass"),
        ("eval.env=os.path", "eval.env: env=os.path is not a simulator adapter"),
        ("head._target_=os.path.join", "head._target_=os.path.join is not an ActionHead subclass"),
        ("head._target_=no.such.Head", "head._target_=no.such.Head cannot be imported"),
        ("model.builder=no.such.build", None),  # met when the model is built (below)
    ],
)
def test_a_plugin_path_that_names_nothing_or_the_wrong_thing_is_one_message(override, message):
    from test_validate import composed

    from vista_exp.errors import VistaError
    from vista_exp.validate import validate

    cfg = composed("run", "profile=smoke", "data=metaworld_mt10", override)
    if message is None:
        from vista_exp.models.backbones import build_backbone

        with pytest.raises(VistaError, match=r"model.builder=no.such.build cannot be imported") as err:
            build_backbone(cfg.model, None)
        assert "model.builder=vista_exp.models.backbones.build_prismatic" in err.value.fix
        return
    with pytest.raises(VistaError) as err:
        validate(cfg, "run")
    assert message in err.value.problem
