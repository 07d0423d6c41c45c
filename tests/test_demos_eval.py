"""vista-demos (parallel, resumable, regenerable) and vista-eval end to end on Meta-World."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

os.environ.setdefault("MUJOCO_GL", "egl")

import clis
from conftest import CONF  # noqa: E402

from vista_exp.data.store import EpisodeStore  # noqa: E402
from vista_exp.errors import VistaError  # noqa: E402

BIN = Path(sys.executable).parent
TASKS = "[reach-v3,drawer-close-v3]"


def demos_cfg(path, *extra):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(
            config_name="demos",
            overrides=[
                f"data.path={path}",
                "data.render_size=32",
                "demos.per_task=2",
                "demos.block=1",
                "demos.workers=2",
                f"data.tasks={TASKS}",
                *extra,
            ],
        )


@pytest.mark.slow
def test_demos_write_seeded_successful_episodes_and_resume(mw_store, capsys):
    from vista_exp.demos import run

    store = EpisodeStore(mw_store)
    assert len(store) == 4 and store.action_dim == 4 and store.meta["suite"] == "metaworld_mt10"
    attrs = [store.attrs(i) for i in range(4)]
    assert all(a["success"] and a["source"] == "scripted" and a["seed"] >= 0 for a in attrs)
    assert len({a["seed"] for a in attrs}) == 4 and max(a["seed"] for a in attrs) < 10**9  # eval seeds are held out
    assert sorted({a["language"] for a in attrs}) == ["close the drawer", "reach the red goal"]
    run(demos_cfg(mw_store))  # a re-run finds every shard written
    assert "4 shard(s) already written, 0 to generate" in capsys.readouterr().out
    assert len(EpisodeStore(mw_store)) == 4


@pytest.mark.slow
def test_a_demonstration_regenerates_exactly_from_its_seed(mw_store):
    from vista_exp.envs import METAWORLD, make_env
    from vista_exp.envs.rollout import noop_mask, run_expert_episode

    store = EpisodeStore(mw_store)
    a = store.attrs(0)
    with make_env(METAWORLD, "metaworld_mt10", a["task"], image_size=32) as env:
        traj = run_expert_episode(env, env.expert(), seed=a["seed"])
    actions = np.stack(traj.actions)
    keep = ~noop_mask(actions)
    np.testing.assert_array_equal(actions[keep], store.actions(0))
    np.testing.assert_array_equal(np.stack(traj.frames["image"])[keep], store.frames(0))


def test_unknown_task_in_demos_is_refused(tmp_path):
    from vista_exp.demos import run

    with pytest.raises(VistaError, match="unknown task"):
        run(demos_cfg(tmp_path / "s", "data.tasks=[fly-v3]"))


@pytest.fixture
def mw_policy(mw_policies) -> Path:
    return mw_policies["discrete"]


@pytest.mark.slow
def test_train_then_eval_cli_writes_results(mw_policy, tmp_path):
    env = {**os.environ, "WANDB_MODE": "offline"}
    info = json.loads((mw_policy / "policy.json").read_text())["data"]
    assert info["suite"] == "metaworld_mt10" and info["tasks"] == ["reach-v3", "drawer-close-v3"]
    ev = clis.run(
        [
            str(BIN / "vista-eval"),
            f"policy={mw_policy}",
            "eval.episodes_per_task=1",
            "eval.max_steps=12",
            "eval.blind_baseline=true",
            f"hydra.run.dir={tmp_path / 'eval'}",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert ev.returncode == 0, ev.stderr[-3000:]
    res = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert 0.0 <= res["success_rate"] <= 1.0 and set(res["per_task"]) == {"reach-v3", "drawer-close-v3"}
    assert res["rhc"] == "8-4" and set(res["variants"]) == {"policy", "blind (blank image)"}
    assert all(e["steps"] <= 12 for e in res["episodes"])
    assert "| **mean** |" in (tmp_path / "eval" / "results.md").read_text()
    assert sorted(p.name for p in (tmp_path / "eval" / "videos").iterdir()) == [
        "drawer-close-v3.mp4",
        "drawer-close-v3_blind.mp4",
        "reach-v3.mp4",
        "reach-v3_blind.mp4",
    ]
    bad = clis.run(
        [str(BIN / "vista-eval"), f"policy={mw_policy}", "eval=libero", "eval.suite=libero_spatial", f"hydra.run.dir={tmp_path / 'eval2'}"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert bad.returncode == 2 and "takes 7" in bad.stderr and "Traceback" not in bad.stderr


@pytest.mark.slow
@pytest.mark.parametrize("num_envs", [1, 2])
def test_eval_worker_error_ends_within_seconds(mw_policy, tmp_path, num_envs):
    """A rendering backend the simulators cannot use ends the evaluation at once: one simulator in this process,
    or several in subprocesses."""
    import time

    start = time.monotonic()
    ev = clis.run(
        [
            str(BIN / "vista-eval"),
            f"policy={mw_policy}",
            "eval.episodes_per_task=2",
            f"eval.num_envs={num_envs}",
            f"hydra.run.dir={tmp_path / 'eval'}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "WANDB_MODE": "offline", "MUJOCO_GL": "glx"},
    )
    assert ev.returncode == 2 and "MUJOCO_GL='glx' is not an offscreen rendering backend" in ev.stderr, ev.stderr[-2000:]
    assert "Traceback" not in ev.stderr and time.monotonic() - start < 60
    assert not (tmp_path / "eval").exists()
