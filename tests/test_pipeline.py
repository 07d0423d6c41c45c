"""vista-run end to end on real Meta-World demonstrations (smoke profile): a sweep trains each artifact once."""

import hashlib
import json
import os
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
from hydra import compose, initialize_config_dir

os.environ.setdefault("MUJOCO_GL", "egl")

import clis
from conftest import CONF  # noqa: E402
from digests import same_as_recorded

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def demo_store(tmp_path_factory):
    from vista_exp.demos import run

    path = tmp_path_factory.mktemp("pipe") / "store"
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(
            config_name="demos",
            overrides=[
                f"data.path={path}",
                "data.render_size=64",
                "demos.per_task=2",
                "demos.block=2",
                "demos.workers=1",
                "data.tasks=[drawer-close-v3]",
            ],
        )
    run(cfg)
    return path


# the digests' commands run at one thread count whatever the suite runs at (pytest-xdist gives each worker one
# core): the float summation order, and so the last bits of a continuous action or a VC value, follow it
PINNED = {"VISTA_THREADS": "2", "OMP_NUM_THREADS": "2"}


def vista_run(store, artifacts, sweep_dir, *args, env=None):
    cmd = [
        str(BIN / "vista-run"),
        "-m",
        "experiment=vista",
        "profile=smoke",
        "data=metaworld_mt10",
        f"data.path={store}",
        "data.tasks=[drawer-close-v3]",
        "data.render_size=64",
        "logger=csv",
        "trainer.progress_bar=none",
        f"pipeline.artifacts={artifacts}",
        f"hydra.sweep.dir={sweep_dir}",
        *args,
    ]
    return clis.run(cmd, capture_output=True, text=True, timeout=900, env=env)


@pytest.fixture(scope="module")
def head_sweep(demo_store, tmp_path_factory) -> SimpleNamespace:
    """`head=discrete,oft` at RHC 8-4 into a fresh artifact tree, at the digests' thread count: the tree, the
    sweep folder, and the trained counts and digests taken at once (later sweeps add to the tree)."""
    from vista_exp.pipeline import trained_counts

    root = tmp_path_factory.mktemp("head_sweep")
    artifacts, sweep = root / "artifacts", root / "sweep"
    proc = vista_run(demo_store, artifacts, sweep, "head=discrete,oft", "eval.execute_horizon=4", env={**os.environ, **PINNED})
    assert proc.returncode == 0, proc.stderr[-3000:]
    return SimpleNamespace(artifacts=artifacts, sweep=sweep, counts=trained_counts(artifacts), digests=results_digests(artifacts, sweep))


@pytest.mark.slow
def test_a_sweep_trains_each_stage_once_and_stage2_per_setting(demo_store, head_sweep, tmp_path):
    """A gamma x loss x RHC sweep on the head sweep's tree: its Stage 0 and Stage 1 serve all 8 jobs, and
    each Stage 2 setting is trained once (gamma 0.1 cosine, the head sweep's discrete student, is reused)."""
    from vista_exp.pipeline import trained_counts

    artifacts = head_sweep.artifacts
    proc = vista_run(
        demo_store, artifacts, tmp_path / "sweep", "stage2.gamma=0.01,0.1", "distill_loss=cosine,l2", "eval.execute_horizon=4,8"
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert trained_counts(artifacts) == {"stage0": 1, "stage1": 1, "stage2": 2 + 3}
    results = sorted((tmp_path / "sweep").rglob("results.json"))
    assert len(results) == 8
    trained = 0
    for path in results:
        r = json.loads(path.read_text())
        assert 0.0 <= r["success_rate"] <= 1.0 and r["rhc"] in ("8-4", "8-8")
        trained += sum(s["trained"] for s in r["pipeline"]["stages"])
        assert (path.parent / "pipeline.json").exists()
    assert trained == 3  # three new Stage 2 settings over the 8 jobs, every other stage reused
    assert proc.stdout.count("evaluation: reused ") == 1  # the head sweep evaluated gamma 0.1 cosine at 8-4
    # a second sweep over RHC only trains nothing
    proc = vista_run(demo_store, artifacts, tmp_path / "again", "eval.execute_horizon=4,8")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert trained_counts(artifacts) == {"stage0": 1, "stage1": 1, "stage2": 5}
    assert proc.stdout.count("): reused ") == 6 and not list(artifacts.glob(".*.tmp"))
    assert proc.stdout.count("evaluation: reused ") == 2  # gamma 0.1 cosine at 8-4 and 8-8 were evaluated above
    # the report renders the sweep
    report = clis.run([str(BIN / "vista-report"), str(tmp_path / "sweep")], capture_output=True, text=True)
    assert report.returncode == 0 and "vista (gamma=0.01, cosine)" in report.stdout
    assert (tmp_path / "sweep" / "report.tex").exists()


@pytest.mark.slow
def test_bad_pipeline_input_is_refused(demo_store, tmp_path):
    proc = vista_run(demo_store, tmp_path / "a", tmp_path / "s", "stage1.batch_size=3")
    assert proc.returncode != 0 and "odd" in proc.stderr and "Traceback" not in proc.stderr
    proc = vista_run(demo_store, tmp_path / "a", tmp_path / "s", "stage2.gamma=-1")
    assert proc.returncode != 0 and "gamma=-1" in proc.stderr
    proc = vista_run(demo_store, tmp_path / "a", tmp_path / "s", "distill_loss=kl")
    assert proc.returncode != 0 and "distill_loss" in proc.stderr


@pytest.mark.slow
def test_a_head_sweep_shares_stage0_and_stage1_and_evaluates_the_oft_student(head_sweep, tmp_path):
    assert head_sweep.counts == {"stage0": 1, "stage1": 1, "stage2": 2}
    heads = {}
    for path in head_sweep.sweep.rglob("results.json"):
        r = json.loads(path.read_text())
        heads[r["pipeline"]["settings"]["head"]] = r
    assert set(heads) == {"discrete", "oft"} and heads["oft"]["rhc"] == "8-4"
    policy = json.loads((Path(heads["oft"]["pipeline"]["policy"]) / "policy.json").read_text())
    assert policy["head"]["name"] == "oft" and policy["parent"]  # an OFT adapter + head on the discrete Stage 1
    # the discrete Stage 2 policy once more, with VC recorded at every query (vista-run refuses VC for an OFT one)
    measured = tmp_path / "vc"
    vc = clis.run(
        [
            str(BIN / "vista-eval"),
            f"policy={heads['discrete']['pipeline']['policy']}",
            "eval.episodes_per_task=2",
            "eval.max_steps=16",
            "eval.num_envs=2",
            "eval.video=false",
            "eval.record_vc=true",
            f"hydra.run.dir={measured}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, **PINNED},
    )
    assert vc.returncode == 0, vc.stderr[-3000:]
    digests = dict(head_sweep.digests)
    digests["vc_episodes"] = episode_digests(measured / "episodes.jsonl")
    assert all(row[-1] != NO_VC for row in digests["vc_episodes"])
    same_numbers_as_recorded(digests)


RECORDED = Path(__file__).parent / "fixtures" / "smoke_pipeline_digests.json"


def results_digests(artifacts: Path, sweep: Path) -> dict:
    """What a refactor must leave unchanged: the sha256 of every stage's weights, and every evaluated episode's
    task, seed, success, steps, executed-action digest and VC values (an artifact's folder hash may change)."""
    weights = {}
    for model in sorted(artifacts.glob("stage*/policy/model.safetensors")):
        stage, head = model.parents[1].name.split("-")[0], json.loads((model.parent / "policy.json").read_text())["head"]["name"]
        weights[f"{stage} {head}"] = hashlib.sha256(model.read_bytes()).hexdigest()
    episodes = {}
    for path in sorted(sweep.rglob("results.json")):
        results = json.loads(path.read_text())
        episodes[results["pipeline"]["settings"]["head"]] = episode_digests(Path(results["evaluation"]) / "episodes.jsonl")
    return {"weights": weights, "episodes": episodes}


def episode_digests(log: Path) -> list[list]:
    """[task, seed, blind, success, steps, executed-action digest, digest of the VC values] per episode, sorted."""
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    return sorted(
        [
            r["task"],
            r["seed"],
            r["blind"],
            r["success"],
            r["steps"],
            r["actions"],
            hashlib.sha256(json.dumps(r["vc"]).encode()).hexdigest()[:16],
        ]
        for r in rows
    )


NO_VC = hashlib.sha256(b"null").hexdigest()[:16]  # the digest of an episode recorded without VC


def same_numbers_as_recorded(found: dict) -> None:
    assert found["weights"] and len(found["episodes"]) == 2
    same_as_recorded(RECORDED, found)
